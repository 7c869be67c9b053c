"""The MQTT connection settings: URLs, credentials, TLS files, and the one-line errors for them."""

from __future__ import annotations

import os
import subprocess
import sys

import aiomqtt
import pytest
from aiomqtt.exceptions import MqttConnectError

from fcservice.service.mqtt import (
    PASSWORD_ENV,
    BrokerAddress,
    BrokerConfigError,
    BrokerSecurity,
    BrokerUrlError,
    broker_config,
    describe_failure,
    parse_broker_url,
)


def test_mqtts_is_tls_on_8883_and_credentials_never_come_in_the_url():
    assert parse_broker_url("mqtts://broker") == BrokerAddress("broker", 8883, tls=True)
    assert parse_broker_url("mqtts://broker:9000").port == 9000
    assert parse_broker_url("mqtt://broker") == BrokerAddress("broker", 1883, tls=False)
    assert str(parse_broker_url("broker:1884")) == "mqtt://broker:1884"
    for url in ("mqtt://fcs:secret@broker", "mqtts://fcs@broker:8883"):
        with pytest.raises(BrokerUrlError, match="no user or password in the URL"):
            parse_broker_url(url)
    with pytest.raises(BrokerUrlError, match="mqtt:// or mqtts://"):
        parse_broker_url("ws://broker")


def test_the_password_comes_from_its_file_else_the_environment_and_needs_a_user(tmp_path):
    secret = tmp_path / "password"
    secret.write_text("from file\nsecond line ignored\n")
    config = broker_config("mqtt://b", BrokerSecurity("fcs", secret), environ={PASSWORD_ENV: "from env"})
    assert (config.user, config.password) == ("fcs", "from file")
    assert "from file" not in repr(config)  # never printed with the options
    assert broker_config("mqtt://b", BrokerSecurity("fcs"), environ={PASSWORD_ENV: "from env"}).password == "from env"
    assert broker_config("mqtt://b", BrokerSecurity("fcs"), environ={}).password is None
    assert broker_config("mqtt://b", environ={}) == broker_config("mqtt://b", BrokerSecurity(), environ={})
    with pytest.raises(BrokerConfigError, match="a password needs a user name"):
        broker_config("mqtt://b", BrokerSecurity(password_file=secret), environ={})
    with pytest.raises(BrokerConfigError, match=f"{PASSWORD_ENV}: a password needs a user name"):
        broker_config("mqtt://b", environ={PASSWORD_ENV: "x"})
    with pytest.raises(BrokerConfigError, match="cannot read it .No such file"):
        broker_config("mqtt://b", BrokerSecurity("fcs", tmp_path / "absent"), environ={})
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(BrokerConfigError, match="it is empty"):
        broker_config("mqtt://b", BrokerSecurity("fcs", tmp_path / "empty"), environ={})


def test_tls_options_are_checked_before_anything_connects(tmp_path):
    not_pem = tmp_path / "not.pem"
    not_pem.write_text("hello\n")
    assert broker_config("mqtts://b", environ={}).tls is not None  # the system's trust store
    assert broker_config("mqtt://b", environ={}).tls is None
    cases = [
        ("mqtt://b", BrokerSecurity(ca_file=not_pem), "--mqtt-ca: TLS options need an mqtts:// broker URL"),
        ("mqtts://b", BrokerSecurity(ca_file=tmp_path / "absent.pem"), "--mqtt-ca .*absent.pem: no such file"),
        ("mqtts://b", BrokerSecurity(ca_file=not_pem), "--mqtt-ca .*not PEM CA certificates"),
        ("mqtts://b", BrokerSecurity(cert_file=not_pem), "--mqtt-cert .*not a PEM certificate with its key"),
        ("mqtts://b", BrokerSecurity(key_file=not_pem), "--mqtt-key needs --mqtt-cert"),
    ]
    for url, security, message in cases:
        with pytest.raises(BrokerConfigError, match=message):
            broker_config(url, security, environ={})


def test_connection_failures_are_said_in_words():
    assert describe_failure(MqttConnectError(5)) == "refused the connection: not authorised"
    assert describe_failure(MqttConnectError(4)) == "refused the connection: bad user name or password"
    assert describe_failure(aiomqtt.MqttError("[SSL: CERTIFICATE_VERIFY_FAILED] certificate verify failed")) \
        .startswith("TLS handshake failed: [SSL: CERTIFICATE_VERIFY_FAILED]")
    assert describe_failure(aiomqtt.MqttError("[Errno 111] Connection refused")) \
        == "unreachable: [Errno 111] Connection refused"
    assert describe_failure(aiomqtt.MqttError("Operation timed out")) == "unreachable: Operation timed out"
    assert "client certificate (--mqtt-cert)" in describe_failure(aiomqtt.MqttError("Operation timed out"), tls=True)


@pytest.mark.parametrize("argv, message", [
    (["--mqtt", "mqtt://fcs:pw@broker"], "no user or password in the URL"),
    (["--mqtt", "mqtts://broker", "--mqtt-user", "fcs", "--mqtt-password-file", "/nonexistent/pw"],
     "MQTT password file /nonexistent/pw: cannot read it"),
    (["--mqtt-user", "fcs"], "--mqtt-user: needs a broker"),
    (["--mqtt", "mqtt://broker", "--mqtt-ca", "/etc/hostname"], "TLS options need an mqtts://"),
])
def test_the_cli_says_what_is_wrong_in_one_line(argv, message):
    done = subprocess.run([sys.executable, "-m", "fcservice", "run", *argv], capture_output=True, text=True,
                          timeout=60, env={k: v for k, v in os.environ.items() if k != PASSWORD_ENV})
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and message in done.stderr, done.stderr

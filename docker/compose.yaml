# The SITL demo: an MQTT broker, the simulated vehicle and the flight-control service.
#
#   docker compose -f docker/compose.yaml up --build             # fly iv-circle with nnfobc
#   FC_SCENARIO=iv-eight FC_LAW=sosmc docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml --profile viewer up    # ... and print the telemetry
#
# Variables (all optional): FC_SCENARIO (default iv-circle; `fcplant --help` lists them),
# FC_LAW (default nnfobc), FC_MQTT_PORT (host port of the broker, default 1883, on the
# host's loopback only), FC_GCS_PORT (host UDP port of the ground-station link, default 14550),
# FC_MQTT_USER (default fcs) and FC_MQTT_PASSWORD_FILE (default docker/mqtt_password, the demo's
# password: set your own, docker/README.md says how). The broker lets in only that user; the
# password reaches each container as a secret file, never on a command line.
#
# Inside the compose network the containers find each other by service name, like PX4 SITL
# does on one host: the plant's API link sends to fcservice:14540, the service publishes to
# mosquitto:1883, and the plant's GCS link listens on 14550 for a ground station on the host.
# How to watch, connect a ground station and stop: docker/README.md.

x-app: &app
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: fcservice:sitl
  init: true  # a real PID 1 forwards SIGTERM/SIGINT to the Python process

services:
  mosquitto:
    image: eclipse-mosquitto:2
    volumes:
      - ./mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
    secrets: [mqtt_password]
    # The password file mosquitto.conf names, made from the secret at each start: a
    # "user:password" line hashed in place by mosquitto_passwd -U (no password in argv), handed
    # to the user mosquitto drops to when started as root, as the image does.
    command:
      - sh
      - -c
      - >-
        umask 077 &&
        printf '%s:%s\n' "${FC_MQTT_USER:-fcs}" "$$(head -n 1 /run/secrets/mqtt_password)" >/mosquitto/data/passwd &&
        mosquitto_passwd -U /mosquitto/data/passwd &&
        { [ "$$(id -u)" != 0 ] || chown mosquitto:mosquitto /mosquitto/data/passwd; } &&
        exec mosquitto -c /mosquitto/config/mosquitto.conf
    ports:
      - "127.0.0.1:${FC_MQTT_PORT:-1883}:1883"
    restart: unless-stopped
    healthcheck:
      # A TCP socket listening on 1883 (0x075B): needs only grep, which every image has.
      test: ["CMD-SHELL", "grep -qsE '^ *[0-9]+: [0-9A-F]+:075B [0-9A-F]+:0000 0A ' /proc/net/tcp /proc/net/tcp6"]
      interval: 5s
      timeout: 3s
      retries: 3
      start_period: 5s

  plant:
    <<: *app
    command:
      - fcplant
      # the ideal plant, as `fcservice demo`: at PX4 fidelity the demo flight is not yet repeatable (README)
      - --fidelity
      - ideal
      - --api
      - fcservice:14540
      - --api-bind
      - 0.0.0.0:14580
      - --gcs
      - udpin:0.0.0.0:14550
      - --scenario
      - ${FC_SCENARIO:-iv-circle}
    ports:
      - "${FC_GCS_PORT:-14550}:14550/udp"
    stop_signal: SIGINT
    restart: unless-stopped
    healthcheck:
      # The GCS link's UDP socket on 14550 (0x38D6) is bound: the plant is up and serving.
      test: ["CMD-SHELL", "grep -qsE '^ *[0-9]+: [0-9A-F]+:38D6 ' /proc/net/udp /proc/net/udp6"]
      interval: 5s
      timeout: 3s
      retries: 3
      start_period: 20s

  fcservice:
    <<: *app
    command:
      - fcservice
      - run
      - --vehicle
      - udpin:0.0.0.0:14540
      - --scenario
      - ${FC_SCENARIO:-iv-circle}
      - --law
      - ${FC_LAW:-nnfobc}
      - --mqtt
      - mqtt://mosquitto:1883
      - --mqtt-user
      - ${FC_MQTT_USER:-fcs}
      - --mqtt-password-file
      - /run/secrets/mqtt_password
      - --out
      - /home/fc/runs
    volumes:
      - runs:/home/fc/runs
    secrets: [mqtt_password]
    depends_on:
      mosquitto:
        condition: service_healthy
      plant:
        condition: service_healthy
    # A flight that lands exits 0 and stays down (`docker compose restart fcservice` flies
    # again); a crash or an aborted flight is retried.
    restart: on-failure
    stop_grace_period: 30s  # SIGTERM asks the autopilot to land first
    healthcheck:
      # The service writes every frame it sends or receives (1 Hz heartbeat at least) to
      # its run folder's flight.tlog: a log touched in the last 5 s means its loop is alive.
      test:
        - CMD
        - python
        - -c
        - >-
          import pathlib, sys, time;
          ages = [time.time() - p.stat().st_mtime for p in pathlib.Path('/home/fc/runs').glob('*/flight.tlog')];
          sys.exit(0 if ages and min(ages) < 5 else 1)
      interval: 5s
      timeout: 3s
      retries: 3
      start_period: 20s

  viewer:
    <<: *app
    profiles: [viewer]
    command:
      - python
      - -c
      - |
        import asyncio, sys, aiomqtt

        async def main(broker, user, password_file):
            host, port = broker.rsplit(":", 1)
            with open(password_file) as file:
                password = file.readline().rstrip("\n")
            async with aiomqtt.Client(host, int(port), username=user, password=password) as client:
                await client.subscribe("fcs/#")
                async for message in client.messages:
                    print(message.topic, message.payload.decode(), flush=True)

        asyncio.run(main(*sys.argv[1:]))
      - mosquitto:1883
      - ${FC_MQTT_USER:-fcs}
      - /run/secrets/mqtt_password
    secrets: [mqtt_password]
    depends_on:
      mosquitto:
        condition: service_healthy
    restart: on-failure

volumes:
  runs:

secrets:
  mqtt_password:
    file: ${FC_MQTT_PASSWORD_FILE:-./mqtt_password}

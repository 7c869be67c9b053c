# MAVLink 2 signing between the vehicle and the service: add this file to turn it on.
#
#   python -c "import secrets; print(secrets.token_hex(32))" > docker/signing.key
#   docker compose -f docker/compose.yaml -f docker/compose.signing.yaml up --build
#
# FC_SIGNING_KEY names another key file (default docker/signing.key; 64 hex characters, readable
# by the containers' user, uid 1000). Both containers get it as a secret file and find it
# through FC_SIGNING_KEY_FILE, the default of `fcplant --signing-key` and `fcservice run
# --signing-key`: every frame is then signed, unsigned ones but heartbeats are refused, on the
# API link and on the ground-station port alike, so a ground station needs the key too.

services:
  plant:
    environment:
      FC_SIGNING_KEY_FILE: /run/secrets/mavlink_signing_key
    secrets: [mavlink_signing_key]
  fcservice:
    environment:
      FC_SIGNING_KEY_FILE: /run/secrets/mavlink_signing_key
    secrets: [mavlink_signing_key]

secrets:
  mavlink_signing_key:
    file: ${FC_SIGNING_KEY:-./signing.key}

# Headless flights for CI systems that use containers (see docker/README.md).
#   docker compose -f docker/compose.yaml run --rm fly                  # the survey, report in ./out
#   MISSION=missions/paper_fig9.yaml docker compose -f docker/compose.yaml run --rm fly
#   docker compose -f docker/compose.yaml up sitl                       # a vehicle for a GCS on the host
services:
  fly:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: ppg-sitl
    # exit code: 0 only when the mission completed
    command: ["fly", "${MISSION:-missions/survey.plan}", "--speedup", "max", "--report", "/out/report"]
    volumes:
      - ./out:/out
  sitl:
    image: ppg-sitl
    build:
      context: ..
      dockerfile: docker/Dockerfile
    # bridge networking: the vehicle sends to the host's ground station through the gateway
    command: ["run", "--out", "host.docker.internal:14550", "--gcs-port", "0"]
    extra_hosts:
      - "host.docker.internal:host-gateway"
    # host networking instead (Linux): remove command/extra_hosts above and use
    # network_mode: host   with   command: ["run"]

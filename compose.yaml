# daa-service beside a real ArduCopter SITL, for machines with Docker (none runs in this project's CI).
#   docker compose up --build          (SITL_DIR: the folder holding the `arducopter` binary, default ../shared/sitl)
# The SITL image is built here from that local binary (docker/sitl/Dockerfile): no SITL image from outside.
# The service shares the SITL container's network, so the SITL config's tcp:127.0.0.1:5762 (SERIAL1, a
# companion port that streams nothing until asked) works unchanged.
services:
  sitl:
    build:
      context: .
      dockerfile: docker/sitl/Dockerfile
      additional_contexts:
        sitl: ${SITL_DIR:-../shared/sitl}
    ports:
      - "127.0.0.1:5760:5760"
      - "127.0.0.1:5763:5763"
  daa-service:
    build: .
    depends_on:
      - sitl
    network_mode: "service:sitl"
    volumes:
      - ./configs/arducopter-sitl.toml:/etc/daa-service/config.toml:ro
    restart: on-failure

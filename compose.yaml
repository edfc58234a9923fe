# daa-service beside an ArduPilot SITL, for machines with Docker (none runs in this project's CI).
#   SITL_IMAGE=<an ArduCopter SITL image> docker compose up
# The service shares the SITL container's network, so the SITL config's tcp:127.0.0.1:5762 (SERIAL1, a
# companion port that streams nothing until asked) works unchanged.
services:
  sitl:
    image: ${SITL_IMAGE:-ardupilot/ardupilot-sitl:latest}
    command: >-
      sim_vehicle.py -v ArduCopter -f quad --no-rebuild --no-mavproxy
      --custom-location=51.5,-0.1,50,0 -A "--serial1=tcp:5762"
    ports:
      - "127.0.0.1:5760:5760"
  daa-service:
    build: .
    depends_on:
      - sitl
    network_mode: "service:sitl"
    volumes:
      - ./configs/arducopter-sitl.toml:/etc/daa-service/config.toml:ro
    restart: on-failure

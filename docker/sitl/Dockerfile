# A real ArduCopter SITL as an image, built from a local binary: nothing is pulled but the base image.
#   docker compose build sitl        (SITL_DIR: the folder holding `arducopter`, default ../shared/sitl)
# The build context is the project (for the parameter files); the binary comes from the `sitl` context.
FROM debian:bookworm-slim

# The binary needs only libc, libm and libstdc++, which the slim image has (apt itself needs libstdc++).
RUN useradd --system --uid 10002 --create-home --shell /usr/sbin/nologin sitl

# `sitl` is a build context (compose's additional_contexts), not an earlier stage
# hadolint ignore=DL3022
COPY --from=sitl arducopter /opt/sitl/arducopter
COPY tests/sitl/params/copter.parm tests/sitl/params/daa-sitl.parm /opt/sitl/

USER 10002
WORKDIR /home/sitl
# SERIAL0 (a ground station), SERIAL1 (the companion: daa-service), SERIAL2 (an ADS-B source)
EXPOSE 5760 5762 5763
# SITL exits when its parent does: a shell stays as its parent (and as PID 1, forwarding the stop signal).
ENV SPEEDUP=1 HOME_LOCATION=51.5,-0.1,50,0
ENTRYPOINT ["/bin/sh", "-c", "trap 'kill $pid' TERM INT; /opt/sitl/arducopter --model + --speedup \"$SPEEDUP\" --defaults /opt/sitl/copter.parm,/opt/sitl/daa-sitl.parm --home \"$HOME_LOCATION\" -w & pid=$!; wait $pid"]

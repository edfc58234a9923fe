# daa-service: a slim image running `daa-service run`.
# docker build -t daa-service . && docker run --rm --network host daa-service
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    DAA_SERVICE_CONFIG=/etc/daa-service/config.toml \
    NUMBA_CACHE_DIR=/var/cache/daa-service/numba

WORKDIR /opt/daa-service
COPY pyproject.toml README.md ./
COPY daa_service ./daa_service
# the compiled kernels built once here (the installed package: -I leaves the sources here off the path), into a
# cache the service's user owns (daa_service/compiled.py)
RUN pip install --no-cache-dir . \
    && useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin daa \
    && mkdir -p "$NUMBA_CACHE_DIR" \
    && python -I -m daa_service.compiled \
    && chown -R 10001 /var/cache/daa-service
COPY configs/default.toml /etc/daa-service/config.toml

USER 10001
ENTRYPOINT ["daa-service"]
CMD ["run"]

# daa-service: a slim image running `daa-service run`.
# docker build -t daa-service . && docker run --rm --network host daa-service
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    DAA_SERVICE_CONFIG=/etc/daa-service/config.toml

WORKDIR /opt/daa-service
COPY pyproject.toml README.md ./
COPY daa_service ./daa_service
RUN pip install --no-cache-dir . \
    && useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin daa
COPY configs/default.toml /etc/daa-service/config.toml

USER 10001
ENTRYPOINT ["daa-service"]
CMD ["run"]

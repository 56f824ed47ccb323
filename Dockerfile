# One image for every role of docker-compose.yml: migrate, Ray head, Ray worker, driver.
FROM python:3.11-slim
WORKDIR /opt/evoplat
COPY requirements-run.lock pyproject.toml README.md ./
RUN pip install --no-cache-dir -r requirements-run.lock
COPY platform platform
COPY workers workers
COPY migrations migrations
COPY jobs jobs
RUN pip install --no-cache-dir --no-deps .
ENV RAY_USAGE_STATS_ENABLED=0

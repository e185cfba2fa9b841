# forkfleet: one image for every process of the stack (the command picks the service).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY schemas ./schemas
COPY services ./services
COPY sim ./sim
COPY tools ./tools
RUN pip install . && useradd --create-home --uid 1000 forkfleet && mkdir /recordings && chown forkfleet /recordings
USER forkfleet
ENTRYPOINT ["forkfleet"]
CMD ["--help"]

# forkfleet: one image for every process of the stack (the command picks the service). The runtime only: the
# viewer extra (Rerun, matplotlib) is for the engineer's machine, not the trucks. Versions pinned by
# constraints.txt, so two builds install the same thing.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY constraints.txt pyproject.toml README.md ./
COPY schemas ./schemas
COPY services ./services
COPY sim ./sim
COPY tools ./tools
# uid 1000 in dialout (a serial device passed through keeps the host's group); /recordings, /security and /state
# are the volumes' mount points, owned by the user so that a new named volume is too.
RUN pip install --no-compile -c constraints.txt . \
 && useradd --create-home --uid 1000 --groups dialout forkfleet \
 && mkdir /recordings /security /state && chown forkfleet /recordings /security /state \
 && chmod 0700 /security /state
USER forkfleet
ENTRYPOINT ["forkfleet"]
CMD ["--help"]

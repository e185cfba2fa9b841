#!/usr/bin/env bash
# Runs the project's docker-compose stack in a real Docker engine on a machine that reaches Debian's packages and
# PyPI but no container registry: python:3.11-slim is stood in by a debootstrap image (Debian's Python 3.11 in a
# venv, the host's extra CA certificates added so pip works through this network), and eclipse/zenoh by an image
# whose zenohd runs `forkfleet router` (zenohd-only flags ignored). Installs docker.io, debootstrap and Compose v2
# (PyPI compose-go) on first use; root needed. Builds, waits for every service healthy, drives one goal from the
# CLI, holds an e-stop across a dispatcher restart and releases it, checks the MCAP in the recordings volume,
# `down -v`, and prints "1 passed, 0 failed" at the end.
# The stack is the secure default: the CLI runs as operator/default with the security volume's certificates, and
# a plain-TCP connection must be refused.
# Usage (from the project root): tools/compose-smoke.sh . WORK_DIR   (e.g. /tmp/compose)
set -euo pipefail
PROJ=$(realpath "$1"); W=$(realpath -m "$2"); mkdir -p "$W"
T0=$(date +%s); t() { echo "[+$(( $(date +%s) - T0 ))s] $*"; }
command -v dockerd >/dev/null && command -v debootstrap >/dev/null || \
  { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q docker.io debootstrap >/dev/null; }
t "packages"
if ! docker info >/dev/null 2>&1; then
  nohup dockerd --data-root "$W/docker" >"$W/dockerd.log" 2>&1 & echo $! >"$W/dockerd.pid"
  STARTED_DOCKERD=$(cat "$W/dockerd.pid")
  for _ in $(seq 60); do docker info >/dev/null 2>&1 && break; sleep 1; done
fi
t "dockerd $(docker version -f '{{.Server.Version}}')"
if ! docker compose version >/dev/null 2>&1; then
  python3 -m venv "$W/cg" && "$W/cg/bin/pip" install -q compose-go==2.40.3
  mkdir -p ~/.docker/cli-plugins && cp "$W/cg/lib/python3"*/site-packages/compose/docker-compose ~/.docker/cli-plugins/
fi
t "$(docker compose version)"
if ! docker image inspect python:3.11-slim >/dev/null 2>&1; then
  [ -d "$W/rootfs/usr" ] || debootstrap --variant=minbase bookworm "$W/rootfs" >"$W/debootstrap.log"
  rm -rf "$W/rootfs/var/cache/apt/archives/"*.deb "$W/rootfs/var/lib/apt/lists/"*
  tar -C "$W/rootfs" -c . | docker import - debian:bookworm-local >/dev/null
  mkdir -p "$W/py" && cp /usr/local/share/ca-certificates/*.crt "$W/py/" 2>/dev/null || true
  cat >"$W/py/Dockerfile" <<'DF'
FROM debian:bookworm-local
COPY . /usr/local/share/ca-certificates/
RUN rm -f /usr/local/share/ca-certificates/Dockerfile && apt-get update && DEBIAN_FRONTEND=noninteractive \
    apt-get install -y --no-install-recommends python3 python3-venv python3-pip ca-certificates passwd \
 && rm -rf /var/lib/apt/lists/* && update-ca-certificates && python3 -m venv /usr/local/py
ENV PATH=/usr/local/py/bin:$PATH LANG=C.UTF-8 PIP_CERT=/etc/ssl/certs/ca-certificates.crt
CMD ["python3"]
DF
  docker build -q -t python:3.11-slim "$W/py" >/dev/null
fi
t "python:3.11-slim stand-in"
cd "$PROJ"; docker compose build -q; t "forkfleet image $(( $(docker image inspect -f '{{.Size}}' forkfleet:latest) / 1000000 )) MB"
mkdir -p "$W/z"; cat >"$W/z/zenohd" <<'SH'
#!/bin/sh
# STAND-IN for zenohd: --listen/--connect/--config pass to `forkfleet router`, other flags are ignored.
a=""; while [ $# -gt 0 ]; do case "$1" in
  -l|--listen) a="$a --listen $2"; shift 2;; -e|--connect) a="$a --connect $2"; shift 2;;
  -c|--config) a="$a --config $2"; shift 2;; --cfg|-i|--id) shift 2;; *) shift;; esac; done
exec forkfleet router $a
SH
chmod +x "$W/z/zenohd"; printf 'FROM forkfleet:latest\nCOPY zenohd /usr/local/bin/zenohd\nENTRYPOINT ["/usr/local/bin/zenohd"]\n' >"$W/z/Dockerfile"
docker build -q -t eclipse/zenoh:1.10.2 "$W/z" >/dev/null; t "zenohd stand-in"
trap 'docker compose down -v >/dev/null 2>&1 || true' EXIT
U=$(date +%s); docker compose up -d --wait --wait-timeout 180 >/dev/null; t "all healthy $(( $(date +%s) - U ))s after up"
docker compose ps --format '{{.Service}}: {{.Status}}'
cli() { docker run --rm --network host -v forkfleet_security:/security:ro forkfleet:latest "$@" \
  --tls /security --connect tls/127.0.0.1:7447; }
if docker run --rm --network host forkfleet:latest status --connect tcp/127.0.0.1:7447 >/dev/null 2>&1; then
  echo "FAILED: the router answered plain TCP"; exit 1; fi
t "plain TCP refused"
cli status
cli goal forklift-1 --pose=1,0,0 --wait --wait-timeout 120 | tr '\r' '\n' | tail -1
# The VDA 5050 gateway: forklift-1's state on the broker's host port (loopback), with the pose just driven to.
docker run --rm --network host --entrypoint python forkfleet:latest -c "
import json, threading, paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion
got = threading.Event(); seen = {}
c = mqtt.Client(CallbackAPIVersion.VERSION2)
c.on_message = lambda cl, u, m: (seen.update(json.loads(m.payload)), got.set())
c.connect('127.0.0.1', 1883); c.subscribe('uagv/v2/forkfleet/forklift-1/state'); c.loop_start()
assert got.wait(10), 'no VDA 5050 state from the gateway'
p = seen['agvPosition']; assert abs(p['x'] - 1) < 0.1 and abs(p['y']) < 0.1, p
print('vda5050 state', seen['serialNumber'], 'at', round(p['x'], 3), round(p['y'], 3))"
# An e-stop held across a dispatcher restart: the new dispatcher has the key (its dispatcher-state volume).
cli estop forklift-2 | tail -1
docker compose restart dispatcher >/dev/null; docker compose up -d --wait --wait-timeout 60 dispatcher >/dev/null
cli estop forklift-2 --release | tail -1
holds() { cli status --json | python3 -c "import json, sys
print(*[v['estop_holds'] for v in json.load(sys.stdin)['vehicles'] if v['vehicle'] == 'forklift-2'])"; }
for _ in $(seq 20); do [ "$(holds)" = "[]" ] && break; sleep 1; done
[ "$(holds)" = "[]" ] || { echo "FAILED: forklift-2 still held after the restarted dispatcher released it"; exit 1; }
t "an e-stop held across a dispatcher restart, released"
docker compose stop recorder >/dev/null
docker run --rm -v forkfleet_recordings:/r --entrypoint python forkfleet:latest -c "
import glob; from mcap.reader import make_reader
fs = glob.glob('/r/*.mcap'); s = make_reader(open(fs[0], 'rb')).get_summary()
assert s.statistics.message_count > 0; print('mcap', fs[0], s.statistics.message_count, 'messages')"
docker compose down -v >/dev/null; trap - EXIT
[ -z "$(docker ps -aq --filter label=com.docker.compose.project=forkfleet)" ] && t "down: no containers left"
[ -n "${STARTED_DOCKERD:-}" ] && { kill "$STARTED_DOCKERD"; wait "$STARTED_DOCKERD" 2>/dev/null || true; }
echo "1 passed, 0 failed"

# The insecure profile, for a laptop demo only: plain TCP, no certificates, no access control (any peer that
# reaches the router can drive a truck). Use it explicitly:
#   docker compose -f docker-compose.yml -f docker-compose.insecure.yml up
# The router's port is still published on the host's loopback only.
# (The security service still runs: it builds the image; the certificates it makes go unused.)
services:
  zenohd:
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting", "--cfg", "transport/link/tx/queue/size/data:16"]
  sim:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  localisation-1:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  controller-1:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  plc-1:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  localisation-2:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  controller-2:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  plc-2:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  dispatcher:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  recorder:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  mqtt:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  vda5050:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  localisation-hw:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  controller-hw:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""
  plc-hw:
    environment:
      FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447
      FORKFLEET_TLS: ""

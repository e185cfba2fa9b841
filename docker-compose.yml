# forkfleet: the whole stack, secured. `docker compose up` runs two simulated trucks (profile `sim`, the default set
# in .env); `COMPOSE_PROFILES=hardware docker compose up` runs one truck's onboard services against real serial
# devices instead (set NAV200_DEVICE and PLC_DEVICE). The router takes mutual TLS only and enforces the fleet's ACL:
# the one-shot `security` service makes the certificates on first use (from deploy/fleet.json) into the `security`
# volume, every process connects as its own identity. The router's TLS port is published on the host's loopback only;
# nothing listens in plain TCP. For a laptop demo without TLS: `docker compose -f docker-compose.yml -f
# docker-compose.insecure.yml up` (the insecure profile). Recordings go to the `recordings` volume. Each service's
# health check asks whether its liveliness token is up.
name: forkfleet

x-forkfleet: &forkfleet
  image: forkfleet:latest
  pull_policy: never  # built once, by the security service
  restart: unless-stopped
  depends_on:
    zenohd:
      condition: service_healthy
  environment:
    FORKFLEET_ZENOH_CONNECT: tls/zenohd:7447
    FORKFLEET_TLS: /security
  volumes:
    - security:/security:ro

services:
  security:
    build: .
    image: forkfleet:latest
    restart: "no"
    command: ["security", "init", "--fleet", "/etc/forkfleet/fleet.json", "--out", "/security", "--keep",
              "--host", "zenohd"]
    volumes:
      - security:/security
      - ./deploy/fleet.json:/etc/forkfleet/fleet.json:ro

  zenohd:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    # The router's whole configuration (TLS listener on 7447, the ACL, size limits, forkfleet's 16 data batches
    # per link) is the file `forkfleet security init` wrote.
    command: ["-c", "/security/router.json5"]
    depends_on:
      security:
        condition: service_completed_successfully
    volumes:
      - security:/security:ro
    ports:
      - "127.0.0.1:7447:7447"
    healthcheck:
      # Listening on 7447 (0x1D17, state 0A), read from /proc: no tool is needed in the router's image.
      test: ["CMD-SHELL", "grep -Eq ':1D17 [0-9A-F:]+ 0A ' /proc/net/tcp /proc/net/tcp6"]
      interval: 2s
      timeout: 2s
      retries: 30

  sim:
    <<: *forkfleet
    profiles: ["sim"]
    command: ["sim", "serve", "--names", "forklift-1,forklift-2", "--host", "0.0.0.0", "--base-port", "4000"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/_/alive/sim"]
      interval: 5s
      timeout: 5s
      retries: 10

  localisation-1:
    <<: *forkfleet
    profiles: ["sim"]
    depends_on:
      sim:
        condition: service_healthy
    command: ["localisation", "--vehicle", "forklift-1", "--port", "socket://sim:4000", "--speed-input"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/forklift-1/alive/localisation"]
      interval: 10s
      timeout: 5s
      retries: 3

  controller-1:
    <<: *forkfleet
    profiles: ["sim"]
    command: ["controller", "--vehicle", "forklift-1"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/forklift-1/alive/controller"]
      interval: 10s
      timeout: 5s
      retries: 3

  plc-1:
    <<: *forkfleet
    profiles: ["sim"]
    depends_on:
      sim:
        condition: service_healthy
    command: ["plc", "--vehicle", "forklift-1", "--port", "socket://sim:4001"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/forklift-1/alive/plc"]
      interval: 10s
      timeout: 5s
      retries: 3

  localisation-2:
    <<: *forkfleet
    profiles: ["sim"]
    depends_on:
      sim:
        condition: service_healthy
    command: ["localisation", "--vehicle", "forklift-2", "--port", "socket://sim:4002", "--speed-input"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/forklift-2/alive/localisation"]
      interval: 10s
      timeout: 5s
      retries: 3

  controller-2:
    <<: *forkfleet
    profiles: ["sim"]
    command: ["controller", "--vehicle", "forklift-2"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/forklift-2/alive/controller"]
      interval: 10s
      timeout: 5s
      retries: 3

  plc-2:
    <<: *forkfleet
    profiles: ["sim"]
    depends_on:
      sim:
        condition: service_healthy
    command: ["plc", "--vehicle", "forklift-2", "--port", "socket://sim:4003"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/forklift-2/alive/plc"]
      interval: 10s
      timeout: 5s
      retries: 3

  dispatcher:
    <<: *forkfleet
    # The keys of the e-stops it holds, kept across a restart so that it can still release them.
    command: ["dispatcher", "--estop-keys", "/state/estop-keys.json"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/_/alive/dispatcher"]
      interval: 10s
      timeout: 5s
      retries: 3
    volumes:
      - security:/security:ro
      - dispatcher-state:/state

  recorder:
    <<: *forkfleet
    command: ["record", "--out", "/recordings"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/_/alive/recorder"]
      interval: 10s
      timeout: 5s
      retries: 3
    volumes:
      - security:/security:ro
      - recordings:/recordings

  # VDA 5050: an MQTT broker (amqtt, on the host's loopback only, anonymous: point --broker at the site's own,
  # with TLS and a password, for anything but a lab) and the gateway that lets master controls drive the trucks.
  mqtt:
    <<: *forkfleet
    command: ["broker", "--listen", "0.0.0.0:1883"]
    ports:
      - "127.0.0.1:1883:1883"
    healthcheck:
      # Listening on 1883 (0x075B, state 0A), read from /proc.
      test: ["CMD-SHELL", "grep -Eq ':075B [0-9A-F:]+ 0A ' /proc/net/tcp /proc/net/tcp6"]
      interval: 2s
      timeout: 2s
      retries: 30

  vda5050:
    <<: *forkfleet
    depends_on:
      zenohd:
        condition: service_healthy
      mqtt:
        condition: service_healthy
    command: ["vda5050", "--broker", "mqtt://mqtt:1883"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/_/alive/vda5050"]
      interval: 10s
      timeout: 5s
      retries: 3

  # --- hardware profile: one real truck, serial devices passed through from the host -------------------
  localisation-hw:
    <<: *forkfleet
    profiles: ["hardware"]
    group_add: ["${SERIAL_GROUP:-dialout}"]  # the device's group on the host (a name or a gid)
    devices:
      - "${NAV200_DEVICE:-/dev/ttyS0}:/dev/nav200"
    command: ["localisation", "--vehicle", "${VEHICLE:-forklift-1}", "--port", "/dev/nav200", "--speed-input"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/${VEHICLE:-forklift-1}/alive/localisation"]
      interval: 10s
      timeout: 5s
      retries: 3

  controller-hw:
    <<: *forkfleet
    profiles: ["hardware"]
    command: ["controller", "--vehicle", "${VEHICLE:-forklift-1}"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/${VEHICLE:-forklift-1}/alive/controller"]
      interval: 10s
      timeout: 5s
      retries: 3

  plc-hw:
    <<: *forkfleet
    profiles: ["hardware"]
    group_add: ["${SERIAL_GROUP:-dialout}"]
    devices:
      - "${PLC_DEVICE:-/dev/ttyS1}:/dev/plc"
    command: ["plc", "--vehicle", "${VEHICLE:-forklift-1}", "--port", "/dev/plc"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/${VEHICLE:-forklift-1}/alive/plc"]
      interval: 10s
      timeout: 5s
      retries: 3

volumes:
  recordings:
  security:
  dispatcher-state:

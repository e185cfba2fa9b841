# forkfleet: the whole stack. `docker compose up` runs two simulated trucks (profile `sim`, the default set in
# .env); `COMPOSE_PROFILES=hardware docker compose up` runs one truck's onboard services against real serial
# devices instead (set NAV200_DEVICE and PLC_DEVICE). Endpoints are explicit (no multicast scouting in
# containers); recordings go to the `recordings` volume. Each service's health check asks whether its liveliness
# token is up.
name: forkfleet

x-forkfleet: &forkfleet
  build: .
  image: forkfleet:latest
  restart: unless-stopped
  depends_on:
    zenohd:
      condition: service_started
  environment:
    FORKFLEET_ZENOH_CONNECT: tcp/zenohd:7447

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    # 16 data batches per link before a DROP message is dropped (forkfleet's sessions use the same; see
    # services/common/zenoh_config.py): the recorder keeps every message through short stalls of a busy host.
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting", "--cfg", "transport/link/tx/queue/size/data:16"]
    ports:
      - "7447:7447"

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
    command: ["dispatcher"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/_/alive/dispatcher"]
      interval: 10s
      timeout: 5s
      retries: 3

  recorder:
    <<: *forkfleet
    command: ["record", "--out", "/recordings"]
    healthcheck:
      test: ["CMD", "forkfleet", "check", "fleet/_/alive/recorder"]
      interval: 10s
      timeout: 5s
      retries: 3
    volumes:
      - recordings:/recordings

  # --- hardware profile: one real truck, serial devices passed through from the host -------------------
  localisation-hw:
    <<: *forkfleet
    profiles: ["hardware"]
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

# DQPID under docker compose: one profile per scenario (generated: `make compose`; edit
# services/supervisor/compose.py or the scenarios, not this file).
#
#   docker compose build secrets              # the image (see Dockerfile; offline: ./wheels)
#   docker compose run --rm secrets husky     # fresh credentials for the run: ./secrets/husky/
#   docker compose --profile husky up         # runs scenarios/husky.toml, exits when done
#   docker compose --profile husky ps -a      # husky-supervisor's exit code: the run's
#
# Every container ends with the run; --abort-on-container-exit would stop the run early (an
# agent ends before the supervisor has written the summary).
#
# The run lands in the `runs` volume under /runs/<profile>/ (run.mcap, summary.json,
# scenario.toml, replay/, checkpoints/); a new `up` moves the previous run's files to
# /runs/<profile>/previous-<ns>/. DQPID_SCENARIOS mounts another folder of scenario files,
# DQPID_IMAGE names another image, DQPID_BASE another base image for the build.
#
# Secured like `dqpid run`, with Compose secrets: the `secrets` service (`dqpid compose-secrets
# [PROFILE ...]`, every profile if none is named) writes a new user and password for every
# role, a CA and the router's certificate to DQPID_SECRETS (default ./secrets)/<profile>/
# (0600). Each container is granted only its own files, under /run/secrets/: the router
# every role's user (it checks each session's user and role) and its TLS key, every other
# container its own role and the CA; every link to the router is TLS. Without the files `up`
# fails before the router or any service starts: no profile runs on an open bus. Make them
# afresh before each `up`.

x-dqpid-image: &image
  image: ${DQPID_IMAGE:-dqpid}
  build:
    context: .
    args:
      BASE: ${DQPID_BASE:-python:3.11-slim}
  init: true
  restart: "no"
x-dqpid: &dqpid
  <<: *image
  networks: [dqpid]
  volumes:
    - runs:/runs
    - ${DQPID_SCENARIOS:-./scenarios}:/opt/dqpid/scenarios:ro

services:
  # --- fresh credentials for the profiles named (default: every one), in DQPID_SECRETS
  secrets:
    <<: *image
    profiles: ["secrets"]
    network_mode: none
    volumes:
      - ${DQPID_SECRETS:-./secrets}:/secrets
      - ${DQPID_SCENARIOS:-./scenarios}:/opt/dqpid/scenarios:ro
    entrypoint: ["dqpid", "compose-secrets", "--scenarios", "/opt/dqpid/scenarios", "--out",
                 "/secrets"]

# --- profile first-order: An external plant (examples/first_order_plant.py) joins the run; 200 ...
  first-order-prepare:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["run", "/opt/dqpid/scenarios/first-order.toml", "--out", "/runs/first-order",
              "--prepare", "--run-id", "first-order"]
  first-order-router:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["service", "router", "--run", "first-order", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: first-order-credentials-json, target: credentials.json}
      - {source: first-order-zenoh-users-txt, target: zenoh-users.txt}
      - {source: first-order-hub-pem, target: hub.pem}
      - {source: first-order-hub-key, target: hub.key}
      - {source: first-order-ca-pem, target: ca.pem}
  first-order-logger0:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["service", "logger", "--run", "first-order", "--id", "logger0", "--scenario",
              "/runs/first-order/scenario.toml", "--out", "/runs/first-order", "--mode", "client",
              "--connect", "tls/first-order-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
      first-order-router: {condition: service_started}
    secrets:
      - {source: first-order-credentials-logger0-json, target: credentials-logger0.json}
      - {source: first-order-ca-pem, target: ca.pem}
  first-order-replay0:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["service", "replay", "--run", "first-order", "--id", "replay0", "--scenario",
              "/runs/first-order/scenario.toml", "--data-dir", "/runs/first-order/replay", "--mode",
              "client", "--connect", "tls/first-order-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
      first-order-router: {condition: service_started}
    secrets:
      - {source: first-order-credentials-replay0-json, target: credentials-replay0.json}
      - {source: first-order-ca-pem, target: ca.pem}
  first-order-agent0:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["service", "agent", "--run", "first-order", "--id", "agent0", "--scenario",
              "/runs/first-order/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/first-order/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/first-order-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
      first-order-router: {condition: service_started}
    secrets:
      - {source: first-order-credentials-agent0-json, target: credentials-agent0.json}
      - {source: first-order-ca-pem, target: ca.pem}
  first-order-supervisor:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["run", "/runs/first-order/scenario.toml", "--out", "/runs/first-order", "--external",
              "--run-id", "first-order", "--connect", "tls/first-order-router:7447",
              "--credentials", "/run/secrets/credentials-supervisor.json"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
      first-order-router: {condition: service_started}
    secrets:
      - {source: first-order-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: first-order-ca-pem, target: ca.pem}

# --- profile husky: Clearpath Husky, fixed set point (0.33 m/s, -0.19 rad/s), 400 learning steps
  husky-prepare:
    <<: *dqpid
    profiles: ["husky"]
    command: ["run", "/opt/dqpid/scenarios/husky.toml", "--out", "/runs/husky", "--prepare",
              "--run-id", "husky"]
  husky-router:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "router", "--run", "husky", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: husky-credentials-json, target: credentials.json}
      - {source: husky-zenoh-users-txt, target: zenoh-users.txt}
      - {source: husky-hub-pem, target: hub.pem}
      - {source: husky-hub-key, target: hub.key}
      - {source: husky-ca-pem, target: ca.pem}
  husky-logger0:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "logger", "--run", "husky", "--id", "logger0", "--scenario",
              "/runs/husky/scenario.toml", "--out", "/runs/husky", "--mode", "client", "--connect",
              "tls/husky-router:7447", "--credentials", "/run/secrets/credentials-logger0.json",
              "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
    secrets:
      - {source: husky-credentials-logger0-json, target: credentials-logger0.json}
      - {source: husky-ca-pem, target: ca.pem}
  husky-replay0:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "replay", "--run", "husky", "--id", "replay0", "--scenario",
              "/runs/husky/scenario.toml", "--data-dir", "/runs/husky/replay", "--mode", "client",
              "--connect", "tls/husky-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
    secrets:
      - {source: husky-credentials-replay0-json, target: credentials-replay0.json}
      - {source: husky-ca-pem, target: ca.pem}
  husky-plant0:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "plant", "--run", "husky", "--id", "plant0", "--scenario",
              "/runs/husky/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/husky-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
    secrets:
      - {source: husky-credentials-plant0-json, target: credentials-plant0.json}
      - {source: husky-ca-pem, target: ca.pem}
  husky-agent0:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "agent", "--run", "husky", "--id", "agent0", "--scenario",
              "/runs/husky/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky/checkpoints/agent0", "--mode", "client", "--connect",
              "tls/husky-router:7447", "--credentials", "/run/secrets/credentials-agent0.json",
              "--standalone"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
    secrets:
      - {source: husky-credentials-agent0-json, target: credentials-agent0.json}
      - {source: husky-ca-pem, target: ca.pem}
  husky-supervisor:
    <<: *dqpid
    profiles: ["husky"]
    command: ["run", "/runs/husky/scenario.toml", "--out", "/runs/husky", "--external", "--run-id",
              "husky", "--connect", "tls/husky-router:7447", "--credentials",
              "/run/secrets/credentials-supervisor.json"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
    secrets:
      - {source: husky-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: husky-ca-pem, target: ca.pem}

# --- profile husky-adapt: Husky, 20 set points in 800 s, 200 ms of added command latency at 380 s
  husky-adapt-prepare:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["run", "/opt/dqpid/scenarios/husky-adapt.toml", "--out", "/runs/husky-adapt",
              "--prepare", "--run-id", "husky-adapt"]
  husky-adapt-router:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "router", "--run", "husky-adapt", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: husky-adapt-credentials-json, target: credentials.json}
      - {source: husky-adapt-zenoh-users-txt, target: zenoh-users.txt}
      - {source: husky-adapt-hub-pem, target: hub.pem}
      - {source: husky-adapt-hub-key, target: hub.key}
      - {source: husky-adapt-ca-pem, target: ca.pem}
  husky-adapt-logger0:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "logger", "--run", "husky-adapt", "--id", "logger0", "--scenario",
              "/runs/husky-adapt/scenario.toml", "--out", "/runs/husky-adapt", "--mode", "client",
              "--connect", "tls/husky-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
    secrets:
      - {source: husky-adapt-credentials-logger0-json, target: credentials-logger0.json}
      - {source: husky-adapt-ca-pem, target: ca.pem}
  husky-adapt-replay0:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "replay", "--run", "husky-adapt", "--id", "replay0", "--scenario",
              "/runs/husky-adapt/scenario.toml", "--data-dir", "/runs/husky-adapt/replay", "--mode",
              "client", "--connect", "tls/husky-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
    secrets:
      - {source: husky-adapt-credentials-replay0-json, target: credentials-replay0.json}
      - {source: husky-adapt-ca-pem, target: ca.pem}
  husky-adapt-plant0:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "plant", "--run", "husky-adapt", "--id", "plant0", "--scenario",
              "/runs/husky-adapt/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/husky-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
    secrets:
      - {source: husky-adapt-credentials-plant0-json, target: credentials-plant0.json}
      - {source: husky-adapt-ca-pem, target: ca.pem}
  husky-adapt-agent0:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "agent", "--run", "husky-adapt", "--id", "agent0", "--scenario",
              "/runs/husky-adapt/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-adapt/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
    secrets:
      - {source: husky-adapt-credentials-agent0-json, target: credentials-agent0.json}
      - {source: husky-adapt-ca-pem, target: ca.pem}
  husky-adapt-supervisor:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["run", "/runs/husky-adapt/scenario.toml", "--out", "/runs/husky-adapt", "--external",
              "--run-id", "husky-adapt", "--connect", "tls/husky-adapt-router:7447",
              "--credentials", "/run/secrets/credentials-supervisor.json"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
    secrets:
      - {source: husky-adapt-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: husky-adapt-ca-pem, target: ca.pem}

# --- profile husky-demo: Husky from sluggish PI gains, a ±0.3 m/s, ±0.5 rad/s square wave, 300 ...
  husky-demo-prepare:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["run", "/opt/dqpid/scenarios/husky-demo.toml", "--out", "/runs/husky-demo",
              "--prepare", "--run-id", "husky-demo"]
  husky-demo-router:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "router", "--run", "husky-demo", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: husky-demo-credentials-json, target: credentials.json}
      - {source: husky-demo-zenoh-users-txt, target: zenoh-users.txt}
      - {source: husky-demo-hub-pem, target: hub.pem}
      - {source: husky-demo-hub-key, target: hub.key}
      - {source: husky-demo-ca-pem, target: ca.pem}
  husky-demo-logger0:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "logger", "--run", "husky-demo", "--id", "logger0", "--scenario",
              "/runs/husky-demo/scenario.toml", "--out", "/runs/husky-demo", "--mode", "client",
              "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
    secrets:
      - {source: husky-demo-credentials-logger0-json, target: credentials-logger0.json}
      - {source: husky-demo-ca-pem, target: ca.pem}
  husky-demo-replay0:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "replay", "--run", "husky-demo", "--id", "replay0", "--scenario",
              "/runs/husky-demo/scenario.toml", "--data-dir", "/runs/husky-demo/replay", "--mode",
              "client", "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
    secrets:
      - {source: husky-demo-credentials-replay0-json, target: credentials-replay0.json}
      - {source: husky-demo-ca-pem, target: ca.pem}
  husky-demo-plant0:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "plant", "--run", "husky-demo", "--id", "plant0", "--scenario",
              "/runs/husky-demo/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
    secrets:
      - {source: husky-demo-credentials-plant0-json, target: credentials-plant0.json}
      - {source: husky-demo-ca-pem, target: ca.pem}
  husky-demo-agent0:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "agent", "--run", "husky-demo", "--id", "agent0", "--scenario",
              "/runs/husky-demo/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-demo/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
    secrets:
      - {source: husky-demo-credentials-agent0-json, target: credentials-agent0.json}
      - {source: husky-demo-ca-pem, target: ca.pem}
  husky-demo-supervisor:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["run", "/runs/husky-demo/scenario.toml", "--out", "/runs/husky-demo", "--external",
              "--run-id", "husky-demo", "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/run/secrets/credentials-supervisor.json"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
    secrets:
      - {source: husky-demo-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: husky-demo-ca-pem, target: ca.pem}

# --- profile husky-fast-turn: Husky with w_ref = -1.9 rad/s: unreachable, shows actuator saturation
  husky-fast-turn-prepare:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["run", "/opt/dqpid/scenarios/husky-fast-turn.toml", "--out", "/runs/husky-fast-turn",
              "--prepare", "--run-id", "husky-fast-turn"]
  husky-fast-turn-router:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "router", "--run", "husky-fast-turn", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: husky-fast-turn-credentials-json, target: credentials.json}
      - {source: husky-fast-turn-zenoh-users-txt, target: zenoh-users.txt}
      - {source: husky-fast-turn-hub-pem, target: hub.pem}
      - {source: husky-fast-turn-hub-key, target: hub.key}
      - {source: husky-fast-turn-ca-pem, target: ca.pem}
  husky-fast-turn-logger0:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "logger", "--run", "husky-fast-turn", "--id", "logger0", "--scenario",
              "/runs/husky-fast-turn/scenario.toml", "--out", "/runs/husky-fast-turn", "--mode",
              "client", "--connect", "tls/husky-fast-turn-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
    secrets:
      - {source: husky-fast-turn-credentials-logger0-json, target: credentials-logger0.json}
      - {source: husky-fast-turn-ca-pem, target: ca.pem}
  husky-fast-turn-replay0:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "replay", "--run", "husky-fast-turn", "--id", "replay0", "--scenario",
              "/runs/husky-fast-turn/scenario.toml", "--data-dir", "/runs/husky-fast-turn/replay",
              "--mode", "client", "--connect", "tls/husky-fast-turn-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
    secrets:
      - {source: husky-fast-turn-credentials-replay0-json, target: credentials-replay0.json}
      - {source: husky-fast-turn-ca-pem, target: ca.pem}
  husky-fast-turn-plant0:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "plant", "--run", "husky-fast-turn", "--id", "plant0", "--scenario",
              "/runs/husky-fast-turn/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/husky-fast-turn-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
    secrets:
      - {source: husky-fast-turn-credentials-plant0-json, target: credentials-plant0.json}
      - {source: husky-fast-turn-ca-pem, target: ca.pem}
  husky-fast-turn-agent0:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "agent", "--run", "husky-fast-turn", "--id", "agent0", "--scenario",
              "/runs/husky-fast-turn/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-fast-turn/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-fast-turn-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
    secrets:
      - {source: husky-fast-turn-credentials-agent0-json, target: credentials-agent0.json}
      - {source: husky-fast-turn-ca-pem, target: ca.pem}
  husky-fast-turn-supervisor:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["run", "/runs/husky-fast-turn/scenario.toml", "--out", "/runs/husky-fast-turn",
              "--external", "--run-id", "husky-fast-turn", "--connect",
              "tls/husky-fast-turn-router:7447", "--credentials",
              "/run/secrets/credentials-supervisor.json"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
    secrets:
      - {source: husky-fast-turn-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: husky-fast-turn-ca-pem, target: ca.pem}

# --- profile husky-fleet: Two Huskies, own learners, one shared replay (scope all); husky- ...
  husky-fleet-prepare:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["run", "/opt/dqpid/scenarios/husky-fleet.toml", "--out", "/runs/husky-fleet",
              "--prepare", "--run-id", "husky-fleet"]
  husky-fleet-router:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "router", "--run", "husky-fleet", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: husky-fleet-credentials-json, target: credentials.json}
      - {source: husky-fleet-zenoh-users-txt, target: zenoh-users.txt}
      - {source: husky-fleet-hub-pem, target: hub.pem}
      - {source: husky-fleet-hub-key, target: hub.key}
      - {source: husky-fleet-ca-pem, target: ca.pem}
  husky-fleet-logger0:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "logger", "--run", "husky-fleet", "--id", "logger0", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--out", "/runs/husky-fleet", "--mode", "client",
              "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
    secrets:
      - {source: husky-fleet-credentials-logger0-json, target: credentials-logger0.json}
      - {source: husky-fleet-ca-pem, target: ca.pem}
  husky-fleet-replay0:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "replay", "--run", "husky-fleet", "--id", "replay0", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--data-dir", "/runs/husky-fleet/replay", "--mode",
              "client", "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
    secrets:
      - {source: husky-fleet-credentials-replay0-json, target: credentials-replay0.json}
      - {source: husky-fleet-ca-pem, target: ca.pem}
  husky-fleet-plant0:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "plant", "--run", "husky-fleet", "--id", "plant0", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
    secrets:
      - {source: husky-fleet-credentials-plant0-json, target: credentials-plant0.json}
      - {source: husky-fleet-ca-pem, target: ca.pem}
  husky-fleet-plant1:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "plant", "--run", "husky-fleet", "--id", "plant1", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--index", "1", "--agent-id", "agent1", "--mode",
              "client", "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/run/secrets/credentials-plant1.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
    secrets:
      - {source: husky-fleet-credentials-plant1-json, target: credentials-plant1.json}
      - {source: husky-fleet-ca-pem, target: ca.pem}
  husky-fleet-agent0:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "agent", "--run", "husky-fleet", "--id", "agent0", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-fleet/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
    secrets:
      - {source: husky-fleet-credentials-agent0-json, target: credentials-agent0.json}
      - {source: husky-fleet-ca-pem, target: ca.pem}
  husky-fleet-agent1:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "agent", "--run", "husky-fleet", "--id", "agent1", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--index", "1", "--plant-id", "plant1",
              "--checkpoint-dir", "/runs/husky-fleet/checkpoints/agent1", "--mode", "client",
              "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/run/secrets/credentials-agent1.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
    secrets:
      - {source: husky-fleet-credentials-agent1-json, target: credentials-agent1.json}
      - {source: husky-fleet-ca-pem, target: ca.pem}
  husky-fleet-supervisor:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["run", "/runs/husky-fleet/scenario.toml", "--out", "/runs/husky-fleet", "--external",
              "--run-id", "husky-fleet", "--connect", "tls/husky-fleet-router:7447",
              "--credentials", "/run/secrets/credentials-supervisor.json"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
    secrets:
      - {source: husky-fleet-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: husky-fleet-ca-pem, target: ca.pem}

# --- profile husky-schedule: Husky, 22 set points in 800 s and a plant change at 400 s
  husky-schedule-prepare:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["run", "/opt/dqpid/scenarios/husky-schedule.toml", "--out", "/runs/husky-schedule",
              "--prepare", "--run-id", "husky-schedule"]
  husky-schedule-router:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "router", "--run", "husky-schedule", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: husky-schedule-credentials-json, target: credentials.json}
      - {source: husky-schedule-zenoh-users-txt, target: zenoh-users.txt}
      - {source: husky-schedule-hub-pem, target: hub.pem}
      - {source: husky-schedule-hub-key, target: hub.key}
      - {source: husky-schedule-ca-pem, target: ca.pem}
  husky-schedule-logger0:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "logger", "--run", "husky-schedule", "--id", "logger0", "--scenario",
              "/runs/husky-schedule/scenario.toml", "--out", "/runs/husky-schedule", "--mode",
              "client", "--connect", "tls/husky-schedule-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
    secrets:
      - {source: husky-schedule-credentials-logger0-json, target: credentials-logger0.json}
      - {source: husky-schedule-ca-pem, target: ca.pem}
  husky-schedule-replay0:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "replay", "--run", "husky-schedule", "--id", "replay0", "--scenario",
              "/runs/husky-schedule/scenario.toml", "--data-dir", "/runs/husky-schedule/replay",
              "--mode", "client", "--connect", "tls/husky-schedule-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
    secrets:
      - {source: husky-schedule-credentials-replay0-json, target: credentials-replay0.json}
      - {source: husky-schedule-ca-pem, target: ca.pem}
  husky-schedule-plant0:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "plant", "--run", "husky-schedule", "--id", "plant0", "--scenario",
              "/runs/husky-schedule/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/husky-schedule-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
    secrets:
      - {source: husky-schedule-credentials-plant0-json, target: credentials-plant0.json}
      - {source: husky-schedule-ca-pem, target: ca.pem}
  husky-schedule-agent0:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "agent", "--run", "husky-schedule", "--id", "agent0", "--scenario",
              "/runs/husky-schedule/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-schedule/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-schedule-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
    secrets:
      - {source: husky-schedule-credentials-agent0-json, target: credentials-agent0.json}
      - {source: husky-schedule-ca-pem, target: ca.pem}
  husky-schedule-supervisor:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["run", "/runs/husky-schedule/scenario.toml", "--out", "/runs/husky-schedule",
              "--external", "--run-id", "husky-schedule", "--connect",
              "tls/husky-schedule-router:7447", "--credentials",
              "/run/secrets/credentials-supervisor.json"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
    secrets:
      - {source: husky-schedule-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: husky-schedule-ca-pem, target: ca.pem}

# --- profile quadrotor: Hector-like quadrotor: hover, then (0.07 m/s, 0.22 rad/s), 400 learning ...
  quadrotor-prepare:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["run", "/opt/dqpid/scenarios/quadrotor.toml", "--out", "/runs/quadrotor", "--prepare",
              "--run-id", "quadrotor"]
  quadrotor-router:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "router", "--run", "quadrotor", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: quadrotor-credentials-json, target: credentials.json}
      - {source: quadrotor-zenoh-users-txt, target: zenoh-users.txt}
      - {source: quadrotor-hub-pem, target: hub.pem}
      - {source: quadrotor-hub-key, target: hub.key}
      - {source: quadrotor-ca-pem, target: ca.pem}
  quadrotor-logger0:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "logger", "--run", "quadrotor", "--id", "logger0", "--scenario",
              "/runs/quadrotor/scenario.toml", "--out", "/runs/quadrotor", "--mode", "client",
              "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
    secrets:
      - {source: quadrotor-credentials-logger0-json, target: credentials-logger0.json}
      - {source: quadrotor-ca-pem, target: ca.pem}
  quadrotor-replay0:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "replay", "--run", "quadrotor", "--id", "replay0", "--scenario",
              "/runs/quadrotor/scenario.toml", "--data-dir", "/runs/quadrotor/replay", "--mode",
              "client", "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
    secrets:
      - {source: quadrotor-credentials-replay0-json, target: credentials-replay0.json}
      - {source: quadrotor-ca-pem, target: ca.pem}
  quadrotor-plant0:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "plant", "--run", "quadrotor", "--id", "plant0", "--scenario",
              "/runs/quadrotor/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
    secrets:
      - {source: quadrotor-credentials-plant0-json, target: credentials-plant0.json}
      - {source: quadrotor-ca-pem, target: ca.pem}
  quadrotor-agent0:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "agent", "--run", "quadrotor", "--id", "agent0", "--scenario",
              "/runs/quadrotor/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/quadrotor/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
    secrets:
      - {source: quadrotor-credentials-agent0-json, target: credentials-agent0.json}
      - {source: quadrotor-ca-pem, target: ca.pem}
  quadrotor-supervisor:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["run", "/runs/quadrotor/scenario.toml", "--out", "/runs/quadrotor", "--external",
              "--run-id", "quadrotor", "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/run/secrets/credentials-supervisor.json"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
    secrets:
      - {source: quadrotor-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: quadrotor-ca-pem, target: ca.pem}

# --- profile quadrotor-3dof: Quadrotor tuning v_x, v_z and w_z: hover at 10 m, then climb and ...
  quadrotor-3dof-prepare:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["run", "/opt/dqpid/scenarios/quadrotor-3dof.toml", "--out", "/runs/quadrotor-3dof",
              "--prepare", "--run-id", "quadrotor-3dof"]
  quadrotor-3dof-router:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "router", "--run", "quadrotor-3dof", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: quadrotor-3dof-credentials-json, target: credentials.json}
      - {source: quadrotor-3dof-zenoh-users-txt, target: zenoh-users.txt}
      - {source: quadrotor-3dof-hub-pem, target: hub.pem}
      - {source: quadrotor-3dof-hub-key, target: hub.key}
      - {source: quadrotor-3dof-ca-pem, target: ca.pem}
  quadrotor-3dof-logger0:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "logger", "--run", "quadrotor-3dof", "--id", "logger0", "--scenario",
              "/runs/quadrotor-3dof/scenario.toml", "--out", "/runs/quadrotor-3dof", "--mode",
              "client", "--connect", "tls/quadrotor-3dof-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
    secrets:
      - {source: quadrotor-3dof-credentials-logger0-json, target: credentials-logger0.json}
      - {source: quadrotor-3dof-ca-pem, target: ca.pem}
  quadrotor-3dof-replay0:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "replay", "--run", "quadrotor-3dof", "--id", "replay0", "--scenario",
              "/runs/quadrotor-3dof/scenario.toml", "--data-dir", "/runs/quadrotor-3dof/replay",
              "--mode", "client", "--connect", "tls/quadrotor-3dof-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
    secrets:
      - {source: quadrotor-3dof-credentials-replay0-json, target: credentials-replay0.json}
      - {source: quadrotor-3dof-ca-pem, target: ca.pem}
  quadrotor-3dof-plant0:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "plant", "--run", "quadrotor-3dof", "--id", "plant0", "--scenario",
              "/runs/quadrotor-3dof/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/quadrotor-3dof-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
    secrets:
      - {source: quadrotor-3dof-credentials-plant0-json, target: credentials-plant0.json}
      - {source: quadrotor-3dof-ca-pem, target: ca.pem}
  quadrotor-3dof-agent0:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "agent", "--run", "quadrotor-3dof", "--id", "agent0", "--scenario",
              "/runs/quadrotor-3dof/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/quadrotor-3dof/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/quadrotor-3dof-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
    secrets:
      - {source: quadrotor-3dof-credentials-agent0-json, target: credentials-agent0.json}
      - {source: quadrotor-3dof-ca-pem, target: ca.pem}
  quadrotor-3dof-supervisor:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["run", "/runs/quadrotor-3dof/scenario.toml", "--out", "/runs/quadrotor-3dof",
              "--external", "--run-id", "quadrotor-3dof", "--connect",
              "tls/quadrotor-3dof-router:7447", "--credentials",
              "/run/secrets/credentials-supervisor.json"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
    secrets:
      - {source: quadrotor-3dof-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: quadrotor-3dof-ca-pem, target: ca.pem}

# --- profile quadrotor-adapt: Quadrotor, 20 set points in 800 s, battery sag at 190 s, 300 ms ...
  quadrotor-adapt-prepare:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["run", "/opt/dqpid/scenarios/quadrotor-adapt.toml", "--out", "/runs/quadrotor-adapt",
              "--prepare", "--run-id", "quadrotor-adapt"]
  quadrotor-adapt-router:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "router", "--run", "quadrotor-adapt", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: quadrotor-adapt-credentials-json, target: credentials.json}
      - {source: quadrotor-adapt-zenoh-users-txt, target: zenoh-users.txt}
      - {source: quadrotor-adapt-hub-pem, target: hub.pem}
      - {source: quadrotor-adapt-hub-key, target: hub.key}
      - {source: quadrotor-adapt-ca-pem, target: ca.pem}
  quadrotor-adapt-logger0:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "logger", "--run", "quadrotor-adapt", "--id", "logger0", "--scenario",
              "/runs/quadrotor-adapt/scenario.toml", "--out", "/runs/quadrotor-adapt", "--mode",
              "client", "--connect", "tls/quadrotor-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-logger0.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
    secrets:
      - {source: quadrotor-adapt-credentials-logger0-json, target: credentials-logger0.json}
      - {source: quadrotor-adapt-ca-pem, target: ca.pem}
  quadrotor-adapt-replay0:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "replay", "--run", "quadrotor-adapt", "--id", "replay0", "--scenario",
              "/runs/quadrotor-adapt/scenario.toml", "--data-dir", "/runs/quadrotor-adapt/replay",
              "--mode", "client", "--connect", "tls/quadrotor-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
    secrets:
      - {source: quadrotor-adapt-credentials-replay0-json, target: credentials-replay0.json}
      - {source: quadrotor-adapt-ca-pem, target: ca.pem}
  quadrotor-adapt-plant0:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "plant", "--run", "quadrotor-adapt", "--id", "plant0", "--scenario",
              "/runs/quadrotor-adapt/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/quadrotor-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
    secrets:
      - {source: quadrotor-adapt-credentials-plant0-json, target: credentials-plant0.json}
      - {source: quadrotor-adapt-ca-pem, target: ca.pem}
  quadrotor-adapt-agent0:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "agent", "--run", "quadrotor-adapt", "--id", "agent0", "--scenario",
              "/runs/quadrotor-adapt/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/quadrotor-adapt/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/quadrotor-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
    secrets:
      - {source: quadrotor-adapt-credentials-agent0-json, target: credentials-agent0.json}
      - {source: quadrotor-adapt-ca-pem, target: ca.pem}
  quadrotor-adapt-supervisor:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["run", "/runs/quadrotor-adapt/scenario.toml", "--out", "/runs/quadrotor-adapt",
              "--external", "--run-id", "quadrotor-adapt", "--connect",
              "tls/quadrotor-adapt-router:7447", "--credentials",
              "/run/secrets/credentials-supervisor.json"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
    secrets:
      - {source: quadrotor-adapt-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: quadrotor-adapt-ca-pem, target: ca.pem}

# --- profile quadrotor-schedule: Quadrotor, 19 set points in 800 s and a 30 % thrust derating ...
  quadrotor-schedule-prepare:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["run", "/opt/dqpid/scenarios/quadrotor-schedule.toml", "--out",
              "/runs/quadrotor-schedule", "--prepare", "--run-id", "quadrotor-schedule"]
  quadrotor-schedule-router:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "router", "--run", "quadrotor-schedule", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/run/secrets/credentials.json", "--tls-cert",
              "/run/secrets/hub.pem", "--tls-key", "/run/secrets/hub.key", "--standalone"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
    secrets:
      - {source: quadrotor-schedule-credentials-json, target: credentials.json}
      - {source: quadrotor-schedule-zenoh-users-txt, target: zenoh-users.txt}
      - {source: quadrotor-schedule-hub-pem, target: hub.pem}
      - {source: quadrotor-schedule-hub-key, target: hub.key}
      - {source: quadrotor-schedule-ca-pem, target: ca.pem}
  quadrotor-schedule-logger0:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "logger", "--run", "quadrotor-schedule", "--id", "logger0", "--scenario",
              "/runs/quadrotor-schedule/scenario.toml", "--out", "/runs/quadrotor-schedule",
              "--mode", "client", "--connect", "tls/quadrotor-schedule-router:7447",
              "--credentials", "/run/secrets/credentials-logger0.json", "--standalone",
              "--meta-wait-s", "60.0"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
    secrets:
      - {source: quadrotor-schedule-credentials-logger0-json, target: credentials-logger0.json}
      - {source: quadrotor-schedule-ca-pem, target: ca.pem}
  quadrotor-schedule-replay0:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "replay", "--run", "quadrotor-schedule", "--id", "replay0", "--scenario",
              "/runs/quadrotor-schedule/scenario.toml", "--data-dir",
              "/runs/quadrotor-schedule/replay", "--mode", "client", "--connect",
              "tls/quadrotor-schedule-router:7447", "--credentials",
              "/run/secrets/credentials-replay0.json", "--standalone"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
    secrets:
      - {source: quadrotor-schedule-credentials-replay0-json, target: credentials-replay0.json}
      - {source: quadrotor-schedule-ca-pem, target: ca.pem}
  quadrotor-schedule-plant0:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "plant", "--run", "quadrotor-schedule", "--id", "plant0", "--scenario",
              "/runs/quadrotor-schedule/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/quadrotor-schedule-router:7447",
              "--credentials", "/run/secrets/credentials-plant0.json", "--standalone"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
    secrets:
      - {source: quadrotor-schedule-credentials-plant0-json, target: credentials-plant0.json}
      - {source: quadrotor-schedule-ca-pem, target: ca.pem}
  quadrotor-schedule-agent0:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "agent", "--run", "quadrotor-schedule", "--id", "agent0", "--scenario",
              "/runs/quadrotor-schedule/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/quadrotor-schedule/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/quadrotor-schedule-router:7447", "--credentials",
              "/run/secrets/credentials-agent0.json", "--standalone"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
    secrets:
      - {source: quadrotor-schedule-credentials-agent0-json, target: credentials-agent0.json}
      - {source: quadrotor-schedule-ca-pem, target: ca.pem}
  quadrotor-schedule-supervisor:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["run", "/runs/quadrotor-schedule/scenario.toml", "--out", "/runs/quadrotor-schedule",
              "--external", "--run-id", "quadrotor-schedule", "--connect",
              "tls/quadrotor-schedule-router:7447", "--credentials",
              "/run/secrets/credentials-supervisor.json"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
    secrets:
      - {source: quadrotor-schedule-credentials-supervisor-json, target: credentials-supervisor.json}
      - {source: quadrotor-schedule-ca-pem, target: ca.pem}

secrets:
  # --- profile first-order
  first-order-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/first-order/credentials.json"}
  first-order-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/first-order/zenoh-users.txt"}
  first-order-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/first-order/hub.pem"}
  first-order-hub-key: {file: "${DQPID_SECRETS:-./secrets}/first-order/hub.key"}
  first-order-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/first-order/ca.pem"}
  first-order-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/first-order/credentials-logger0.json"}
  first-order-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/first-order/credentials-replay0.json"}
  first-order-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/first-order/credentials-agent0.json"}
  first-order-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/first-order/credentials-supervisor.json"}
  # --- profile husky
  husky-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/husky/credentials.json"}
  husky-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/husky/zenoh-users.txt"}
  husky-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/husky/hub.pem"}
  husky-hub-key: {file: "${DQPID_SECRETS:-./secrets}/husky/hub.key"}
  husky-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/husky/ca.pem"}
  husky-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/husky/credentials-logger0.json"}
  husky-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/husky/credentials-replay0.json"}
  husky-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/husky/credentials-plant0.json"}
  husky-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/husky/credentials-agent0.json"}
  husky-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/husky/credentials-supervisor.json"}
  # --- profile husky-adapt
  husky-adapt-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/credentials.json"}
  husky-adapt-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/zenoh-users.txt"}
  husky-adapt-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/hub.pem"}
  husky-adapt-hub-key: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/hub.key"}
  husky-adapt-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/ca.pem"}
  husky-adapt-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/credentials-logger0.json"}
  husky-adapt-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/credentials-replay0.json"}
  husky-adapt-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/credentials-plant0.json"}
  husky-adapt-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/credentials-agent0.json"}
  husky-adapt-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/husky-adapt/credentials-supervisor.json"}
  # --- profile husky-demo
  husky-demo-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/credentials.json"}
  husky-demo-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/zenoh-users.txt"}
  husky-demo-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/hub.pem"}
  husky-demo-hub-key: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/hub.key"}
  husky-demo-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/ca.pem"}
  husky-demo-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/credentials-logger0.json"}
  husky-demo-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/credentials-replay0.json"}
  husky-demo-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/credentials-plant0.json"}
  husky-demo-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/credentials-agent0.json"}
  husky-demo-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/husky-demo/credentials-supervisor.json"}
  # --- profile husky-fast-turn
  husky-fast-turn-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/credentials.json"}
  husky-fast-turn-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/zenoh-users.txt"}
  husky-fast-turn-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/hub.pem"}
  husky-fast-turn-hub-key: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/hub.key"}
  husky-fast-turn-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/ca.pem"}
  husky-fast-turn-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/credentials-logger0.json"}
  husky-fast-turn-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/credentials-replay0.json"}
  husky-fast-turn-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/credentials-plant0.json"}
  husky-fast-turn-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/credentials-agent0.json"}
  husky-fast-turn-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fast-turn/credentials-supervisor.json"}
  # --- profile husky-fleet
  husky-fleet-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/credentials.json"}
  husky-fleet-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/zenoh-users.txt"}
  husky-fleet-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/hub.pem"}
  husky-fleet-hub-key: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/hub.key"}
  husky-fleet-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/ca.pem"}
  husky-fleet-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/credentials-logger0.json"}
  husky-fleet-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/credentials-replay0.json"}
  husky-fleet-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/credentials-plant0.json"}
  husky-fleet-credentials-plant1-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/credentials-plant1.json"}
  husky-fleet-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/credentials-agent0.json"}
  husky-fleet-credentials-agent1-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/credentials-agent1.json"}
  husky-fleet-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/husky-fleet/credentials-supervisor.json"}
  # --- profile husky-schedule
  husky-schedule-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/credentials.json"}
  husky-schedule-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/zenoh-users.txt"}
  husky-schedule-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/hub.pem"}
  husky-schedule-hub-key: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/hub.key"}
  husky-schedule-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/ca.pem"}
  husky-schedule-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/credentials-logger0.json"}
  husky-schedule-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/credentials-replay0.json"}
  husky-schedule-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/credentials-plant0.json"}
  husky-schedule-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/credentials-agent0.json"}
  husky-schedule-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/husky-schedule/credentials-supervisor.json"}
  # --- profile quadrotor
  quadrotor-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/credentials.json"}
  quadrotor-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/zenoh-users.txt"}
  quadrotor-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/hub.pem"}
  quadrotor-hub-key: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/hub.key"}
  quadrotor-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/ca.pem"}
  quadrotor-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/credentials-logger0.json"}
  quadrotor-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/credentials-replay0.json"}
  quadrotor-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/credentials-plant0.json"}
  quadrotor-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/credentials-agent0.json"}
  quadrotor-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor/credentials-supervisor.json"}
  # --- profile quadrotor-3dof
  quadrotor-3dof-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/credentials.json"}
  quadrotor-3dof-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/zenoh-users.txt"}
  quadrotor-3dof-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/hub.pem"}
  quadrotor-3dof-hub-key: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/hub.key"}
  quadrotor-3dof-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/ca.pem"}
  quadrotor-3dof-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/credentials-logger0.json"}
  quadrotor-3dof-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/credentials-replay0.json"}
  quadrotor-3dof-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/credentials-plant0.json"}
  quadrotor-3dof-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/credentials-agent0.json"}
  quadrotor-3dof-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-3dof/credentials-supervisor.json"}
  # --- profile quadrotor-adapt
  quadrotor-adapt-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/credentials.json"}
  quadrotor-adapt-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/zenoh-users.txt"}
  quadrotor-adapt-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/hub.pem"}
  quadrotor-adapt-hub-key: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/hub.key"}
  quadrotor-adapt-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/ca.pem"}
  quadrotor-adapt-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/credentials-logger0.json"}
  quadrotor-adapt-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/credentials-replay0.json"}
  quadrotor-adapt-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/credentials-plant0.json"}
  quadrotor-adapt-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/credentials-agent0.json"}
  quadrotor-adapt-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-adapt/credentials-supervisor.json"}
  # --- profile quadrotor-schedule
  quadrotor-schedule-credentials-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/credentials.json"}
  quadrotor-schedule-zenoh-users-txt: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/zenoh-users.txt"}
  quadrotor-schedule-hub-pem: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/hub.pem"}
  quadrotor-schedule-hub-key: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/hub.key"}
  quadrotor-schedule-ca-pem: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/ca.pem"}
  quadrotor-schedule-credentials-logger0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/credentials-logger0.json"}
  quadrotor-schedule-credentials-replay0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/credentials-replay0.json"}
  quadrotor-schedule-credentials-plant0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/credentials-plant0.json"}
  quadrotor-schedule-credentials-agent0-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/credentials-agent0.json"}
  quadrotor-schedule-credentials-supervisor-json: {file: "${DQPID_SECRETS:-./secrets}/quadrotor-schedule/credentials-supervisor.json"}

volumes:
  runs: {}

networks:
  dqpid: {}

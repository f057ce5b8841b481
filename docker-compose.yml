# DQPID under docker compose: one profile per scenario (generated: `make compose`; edit
# services/supervisor/compose.py or the scenarios, not this file).
#
#   docker compose build                      # the image (see Dockerfile; offline: ./wheels)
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
# Secured like `dqpid run`: <profile>-prepare makes the run's credentials, a CA and the
# router's certificate (/runs/<profile>/credentials.json, 0600, and tls/); the router checks
# every session's user and role, and every link to it is TLS.

x-dqpid: &dqpid
  image: ${DQPID_IMAGE:-dqpid}
  build:
    context: .
    args:
      BASE: ${DQPID_BASE:-python:3.11-slim}
  init: true
  restart: "no"
  networks: [dqpid]
  volumes:
    - runs:/runs
    - ${DQPID_SCENARIOS:-./scenarios}:/opt/dqpid/scenarios:ro

services:
# --- profile first-order: An external plant (examples/first_order_plant.py) joins the run; 200 ...
  first-order-prepare:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["run", "/opt/dqpid/scenarios/first-order.toml", "--out", "/runs/first-order",
              "--prepare", "--run-id", "first-order", "--connect", "tls/first-order-router:7447"]
  first-order-router:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["service", "router", "--run", "first-order", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/first-order/credentials.json",
              "--standalone"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
  first-order-logger0:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["service", "logger", "--run", "first-order", "--id", "logger0", "--scenario",
              "/runs/first-order/scenario.toml", "--out", "/runs/first-order", "--mode", "client",
              "--connect", "tls/first-order-router:7447", "--credentials",
              "/runs/first-order/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
      first-order-router: {condition: service_started}
  first-order-replay0:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["service", "replay", "--run", "first-order", "--id", "replay0", "--scenario",
              "/runs/first-order/scenario.toml", "--data-dir", "/runs/first-order/replay", "--mode",
              "client", "--connect", "tls/first-order-router:7447", "--credentials",
              "/runs/first-order/credentials.json", "--standalone"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
      first-order-router: {condition: service_started}
  first-order-agent0:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["service", "agent", "--run", "first-order", "--id", "agent0", "--scenario",
              "/runs/first-order/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/first-order/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/first-order-router:7447", "--credentials",
              "/runs/first-order/credentials.json", "--standalone"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
      first-order-router: {condition: service_started}
  first-order-supervisor:
    <<: *dqpid
    profiles: ["first-order"]
    command: ["run", "/runs/first-order/scenario.toml", "--out", "/runs/first-order", "--external",
              "--run-id", "first-order", "--connect", "tls/first-order-router:7447"]
    depends_on:
      first-order-prepare: {condition: service_completed_successfully}
      first-order-router: {condition: service_started}

# --- profile husky: Clearpath Husky, fixed set point (0.33 m/s, -0.19 rad/s), 400 learning steps
  husky-prepare:
    <<: *dqpid
    profiles: ["husky"]
    command: ["run", "/opt/dqpid/scenarios/husky.toml", "--out", "/runs/husky", "--prepare",
              "--run-id", "husky", "--connect", "tls/husky-router:7447"]
  husky-router:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "router", "--run", "husky", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/husky/credentials.json", "--standalone"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
  husky-logger0:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "logger", "--run", "husky", "--id", "logger0", "--scenario",
              "/runs/husky/scenario.toml", "--out", "/runs/husky", "--mode", "client", "--connect",
              "tls/husky-router:7447", "--credentials", "/runs/husky/credentials.json",
              "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
  husky-replay0:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "replay", "--run", "husky", "--id", "replay0", "--scenario",
              "/runs/husky/scenario.toml", "--data-dir", "/runs/husky/replay", "--mode", "client",
              "--connect", "tls/husky-router:7447", "--credentials", "/runs/husky/credentials.json",
              "--standalone"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
  husky-plant0:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "plant", "--run", "husky", "--id", "plant0", "--scenario",
              "/runs/husky/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/husky-router:7447", "--credentials",
              "/runs/husky/credentials.json", "--standalone"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
  husky-agent0:
    <<: *dqpid
    profiles: ["husky"]
    command: ["service", "agent", "--run", "husky", "--id", "agent0", "--scenario",
              "/runs/husky/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky/checkpoints/agent0", "--mode", "client", "--connect",
              "tls/husky-router:7447", "--credentials", "/runs/husky/credentials.json",
              "--standalone"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}
  husky-supervisor:
    <<: *dqpid
    profiles: ["husky"]
    command: ["run", "/runs/husky/scenario.toml", "--out", "/runs/husky", "--external", "--run-id",
              "husky", "--connect", "tls/husky-router:7447"]
    depends_on:
      husky-prepare: {condition: service_completed_successfully}
      husky-router: {condition: service_started}

# --- profile husky-adapt: Husky, 20 set points in 800 s, 200 ms of added command latency at 380 s
  husky-adapt-prepare:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["run", "/opt/dqpid/scenarios/husky-adapt.toml", "--out", "/runs/husky-adapt",
              "--prepare", "--run-id", "husky-adapt", "--connect", "tls/husky-adapt-router:7447"]
  husky-adapt-router:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "router", "--run", "husky-adapt", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/husky-adapt/credentials.json",
              "--standalone"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
  husky-adapt-logger0:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "logger", "--run", "husky-adapt", "--id", "logger0", "--scenario",
              "/runs/husky-adapt/scenario.toml", "--out", "/runs/husky-adapt", "--mode", "client",
              "--connect", "tls/husky-adapt-router:7447", "--credentials",
              "/runs/husky-adapt/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
  husky-adapt-replay0:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "replay", "--run", "husky-adapt", "--id", "replay0", "--scenario",
              "/runs/husky-adapt/scenario.toml", "--data-dir", "/runs/husky-adapt/replay", "--mode",
              "client", "--connect", "tls/husky-adapt-router:7447", "--credentials",
              "/runs/husky-adapt/credentials.json", "--standalone"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
  husky-adapt-plant0:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "plant", "--run", "husky-adapt", "--id", "plant0", "--scenario",
              "/runs/husky-adapt/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/husky-adapt-router:7447", "--credentials",
              "/runs/husky-adapt/credentials.json", "--standalone"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
  husky-adapt-agent0:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["service", "agent", "--run", "husky-adapt", "--id", "agent0", "--scenario",
              "/runs/husky-adapt/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-adapt/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-adapt-router:7447", "--credentials",
              "/runs/husky-adapt/credentials.json", "--standalone"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}
  husky-adapt-supervisor:
    <<: *dqpid
    profiles: ["husky-adapt"]
    command: ["run", "/runs/husky-adapt/scenario.toml", "--out", "/runs/husky-adapt", "--external",
              "--run-id", "husky-adapt", "--connect", "tls/husky-adapt-router:7447"]
    depends_on:
      husky-adapt-prepare: {condition: service_completed_successfully}
      husky-adapt-router: {condition: service_started}

# --- profile husky-demo: Husky from sluggish PI gains, a ±0.3 m/s, ±0.5 rad/s square wave, 300 ...
  husky-demo-prepare:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["run", "/opt/dqpid/scenarios/husky-demo.toml", "--out", "/runs/husky-demo",
              "--prepare", "--run-id", "husky-demo", "--connect", "tls/husky-demo-router:7447"]
  husky-demo-router:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "router", "--run", "husky-demo", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/husky-demo/credentials.json",
              "--standalone"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
  husky-demo-logger0:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "logger", "--run", "husky-demo", "--id", "logger0", "--scenario",
              "/runs/husky-demo/scenario.toml", "--out", "/runs/husky-demo", "--mode", "client",
              "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/runs/husky-demo/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
  husky-demo-replay0:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "replay", "--run", "husky-demo", "--id", "replay0", "--scenario",
              "/runs/husky-demo/scenario.toml", "--data-dir", "/runs/husky-demo/replay", "--mode",
              "client", "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/runs/husky-demo/credentials.json", "--standalone"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
  husky-demo-plant0:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "plant", "--run", "husky-demo", "--id", "plant0", "--scenario",
              "/runs/husky-demo/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/runs/husky-demo/credentials.json", "--standalone"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
  husky-demo-agent0:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["service", "agent", "--run", "husky-demo", "--id", "agent0", "--scenario",
              "/runs/husky-demo/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-demo/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-demo-router:7447", "--credentials",
              "/runs/husky-demo/credentials.json", "--standalone"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}
  husky-demo-supervisor:
    <<: *dqpid
    profiles: ["husky-demo"]
    command: ["run", "/runs/husky-demo/scenario.toml", "--out", "/runs/husky-demo", "--external",
              "--run-id", "husky-demo", "--connect", "tls/husky-demo-router:7447"]
    depends_on:
      husky-demo-prepare: {condition: service_completed_successfully}
      husky-demo-router: {condition: service_started}

# --- profile husky-fast-turn: Husky with w_ref = -1.9 rad/s: unreachable, shows actuator saturation
  husky-fast-turn-prepare:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["run", "/opt/dqpid/scenarios/husky-fast-turn.toml", "--out", "/runs/husky-fast-turn",
              "--prepare", "--run-id", "husky-fast-turn", "--connect",
              "tls/husky-fast-turn-router:7447"]
  husky-fast-turn-router:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "router", "--run", "husky-fast-turn", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/husky-fast-turn/credentials.json",
              "--standalone"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
  husky-fast-turn-logger0:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "logger", "--run", "husky-fast-turn", "--id", "logger0", "--scenario",
              "/runs/husky-fast-turn/scenario.toml", "--out", "/runs/husky-fast-turn", "--mode",
              "client", "--connect", "tls/husky-fast-turn-router:7447", "--credentials",
              "/runs/husky-fast-turn/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
  husky-fast-turn-replay0:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "replay", "--run", "husky-fast-turn", "--id", "replay0", "--scenario",
              "/runs/husky-fast-turn/scenario.toml", "--data-dir", "/runs/husky-fast-turn/replay",
              "--mode", "client", "--connect", "tls/husky-fast-turn-router:7447", "--credentials",
              "/runs/husky-fast-turn/credentials.json", "--standalone"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
  husky-fast-turn-plant0:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "plant", "--run", "husky-fast-turn", "--id", "plant0", "--scenario",
              "/runs/husky-fast-turn/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/husky-fast-turn-router:7447", "--credentials",
              "/runs/husky-fast-turn/credentials.json", "--standalone"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
  husky-fast-turn-agent0:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["service", "agent", "--run", "husky-fast-turn", "--id", "agent0", "--scenario",
              "/runs/husky-fast-turn/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-fast-turn/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-fast-turn-router:7447", "--credentials",
              "/runs/husky-fast-turn/credentials.json", "--standalone"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}
  husky-fast-turn-supervisor:
    <<: *dqpid
    profiles: ["husky-fast-turn"]
    command: ["run", "/runs/husky-fast-turn/scenario.toml", "--out", "/runs/husky-fast-turn",
              "--external", "--run-id", "husky-fast-turn", "--connect",
              "tls/husky-fast-turn-router:7447"]
    depends_on:
      husky-fast-turn-prepare: {condition: service_completed_successfully}
      husky-fast-turn-router: {condition: service_started}

# --- profile husky-fleet: Two Huskies, own learners, one shared replay (scope all); husky- ...
  husky-fleet-prepare:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["run", "/opt/dqpid/scenarios/husky-fleet.toml", "--out", "/runs/husky-fleet",
              "--prepare", "--run-id", "husky-fleet", "--connect", "tls/husky-fleet-router:7447"]
  husky-fleet-router:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "router", "--run", "husky-fleet", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/husky-fleet/credentials.json",
              "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
  husky-fleet-logger0:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "logger", "--run", "husky-fleet", "--id", "logger0", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--out", "/runs/husky-fleet", "--mode", "client",
              "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/runs/husky-fleet/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
  husky-fleet-replay0:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "replay", "--run", "husky-fleet", "--id", "replay0", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--data-dir", "/runs/husky-fleet/replay", "--mode",
              "client", "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/runs/husky-fleet/credentials.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
  husky-fleet-plant0:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "plant", "--run", "husky-fleet", "--id", "plant0", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/runs/husky-fleet/credentials.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
  husky-fleet-plant1:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "plant", "--run", "husky-fleet", "--id", "plant1", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--index", "1", "--agent-id", "agent1", "--mode",
              "client", "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/runs/husky-fleet/credentials.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
  husky-fleet-agent0:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "agent", "--run", "husky-fleet", "--id", "agent0", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-fleet/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/runs/husky-fleet/credentials.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
  husky-fleet-agent1:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["service", "agent", "--run", "husky-fleet", "--id", "agent1", "--scenario",
              "/runs/husky-fleet/scenario.toml", "--index", "1", "--plant-id", "plant1",
              "--checkpoint-dir", "/runs/husky-fleet/checkpoints/agent1", "--mode", "client",
              "--connect", "tls/husky-fleet-router:7447", "--credentials",
              "/runs/husky-fleet/credentials.json", "--standalone"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}
  husky-fleet-supervisor:
    <<: *dqpid
    profiles: ["husky-fleet"]
    command: ["run", "/runs/husky-fleet/scenario.toml", "--out", "/runs/husky-fleet", "--external",
              "--run-id", "husky-fleet", "--connect", "tls/husky-fleet-router:7447"]
    depends_on:
      husky-fleet-prepare: {condition: service_completed_successfully}
      husky-fleet-router: {condition: service_started}

# --- profile husky-schedule: Husky, 22 set points in 800 s and a plant change at 400 s
  husky-schedule-prepare:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["run", "/opt/dqpid/scenarios/husky-schedule.toml", "--out", "/runs/husky-schedule",
              "--prepare", "--run-id", "husky-schedule", "--connect",
              "tls/husky-schedule-router:7447"]
  husky-schedule-router:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "router", "--run", "husky-schedule", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/husky-schedule/credentials.json",
              "--standalone"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
  husky-schedule-logger0:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "logger", "--run", "husky-schedule", "--id", "logger0", "--scenario",
              "/runs/husky-schedule/scenario.toml", "--out", "/runs/husky-schedule", "--mode",
              "client", "--connect", "tls/husky-schedule-router:7447", "--credentials",
              "/runs/husky-schedule/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
  husky-schedule-replay0:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "replay", "--run", "husky-schedule", "--id", "replay0", "--scenario",
              "/runs/husky-schedule/scenario.toml", "--data-dir", "/runs/husky-schedule/replay",
              "--mode", "client", "--connect", "tls/husky-schedule-router:7447", "--credentials",
              "/runs/husky-schedule/credentials.json", "--standalone"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
  husky-schedule-plant0:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "plant", "--run", "husky-schedule", "--id", "plant0", "--scenario",
              "/runs/husky-schedule/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/husky-schedule-router:7447", "--credentials",
              "/runs/husky-schedule/credentials.json", "--standalone"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
  husky-schedule-agent0:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["service", "agent", "--run", "husky-schedule", "--id", "agent0", "--scenario",
              "/runs/husky-schedule/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/husky-schedule/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/husky-schedule-router:7447", "--credentials",
              "/runs/husky-schedule/credentials.json", "--standalone"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}
  husky-schedule-supervisor:
    <<: *dqpid
    profiles: ["husky-schedule"]
    command: ["run", "/runs/husky-schedule/scenario.toml", "--out", "/runs/husky-schedule",
              "--external", "--run-id", "husky-schedule", "--connect",
              "tls/husky-schedule-router:7447"]
    depends_on:
      husky-schedule-prepare: {condition: service_completed_successfully}
      husky-schedule-router: {condition: service_started}

# --- profile quadrotor: Hector-like quadrotor: hover, then (0.07 m/s, 0.22 rad/s), 400 learning ...
  quadrotor-prepare:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["run", "/opt/dqpid/scenarios/quadrotor.toml", "--out", "/runs/quadrotor", "--prepare",
              "--run-id", "quadrotor", "--connect", "tls/quadrotor-router:7447"]
  quadrotor-router:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "router", "--run", "quadrotor", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/quadrotor/credentials.json",
              "--standalone"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
  quadrotor-logger0:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "logger", "--run", "quadrotor", "--id", "logger0", "--scenario",
              "/runs/quadrotor/scenario.toml", "--out", "/runs/quadrotor", "--mode", "client",
              "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/runs/quadrotor/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
  quadrotor-replay0:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "replay", "--run", "quadrotor", "--id", "replay0", "--scenario",
              "/runs/quadrotor/scenario.toml", "--data-dir", "/runs/quadrotor/replay", "--mode",
              "client", "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/runs/quadrotor/credentials.json", "--standalone"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
  quadrotor-plant0:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "plant", "--run", "quadrotor", "--id", "plant0", "--scenario",
              "/runs/quadrotor/scenario.toml", "--index", "0", "--agent-id", "agent0", "--mode",
              "client", "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/runs/quadrotor/credentials.json", "--standalone"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
  quadrotor-agent0:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["service", "agent", "--run", "quadrotor", "--id", "agent0", "--scenario",
              "/runs/quadrotor/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/quadrotor/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/quadrotor-router:7447", "--credentials",
              "/runs/quadrotor/credentials.json", "--standalone"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}
  quadrotor-supervisor:
    <<: *dqpid
    profiles: ["quadrotor"]
    command: ["run", "/runs/quadrotor/scenario.toml", "--out", "/runs/quadrotor", "--external",
              "--run-id", "quadrotor", "--connect", "tls/quadrotor-router:7447"]
    depends_on:
      quadrotor-prepare: {condition: service_completed_successfully}
      quadrotor-router: {condition: service_started}

# --- profile quadrotor-3dof: Quadrotor tuning v_x, v_z and w_z: hover at 10 m, then climb and ...
  quadrotor-3dof-prepare:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["run", "/opt/dqpid/scenarios/quadrotor-3dof.toml", "--out", "/runs/quadrotor-3dof",
              "--prepare", "--run-id", "quadrotor-3dof", "--connect",
              "tls/quadrotor-3dof-router:7447"]
  quadrotor-3dof-router:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "router", "--run", "quadrotor-3dof", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/quadrotor-3dof/credentials.json",
              "--standalone"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
  quadrotor-3dof-logger0:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "logger", "--run", "quadrotor-3dof", "--id", "logger0", "--scenario",
              "/runs/quadrotor-3dof/scenario.toml", "--out", "/runs/quadrotor-3dof", "--mode",
              "client", "--connect", "tls/quadrotor-3dof-router:7447", "--credentials",
              "/runs/quadrotor-3dof/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
  quadrotor-3dof-replay0:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "replay", "--run", "quadrotor-3dof", "--id", "replay0", "--scenario",
              "/runs/quadrotor-3dof/scenario.toml", "--data-dir", "/runs/quadrotor-3dof/replay",
              "--mode", "client", "--connect", "tls/quadrotor-3dof-router:7447", "--credentials",
              "/runs/quadrotor-3dof/credentials.json", "--standalone"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
  quadrotor-3dof-plant0:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "plant", "--run", "quadrotor-3dof", "--id", "plant0", "--scenario",
              "/runs/quadrotor-3dof/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/quadrotor-3dof-router:7447", "--credentials",
              "/runs/quadrotor-3dof/credentials.json", "--standalone"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
  quadrotor-3dof-agent0:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["service", "agent", "--run", "quadrotor-3dof", "--id", "agent0", "--scenario",
              "/runs/quadrotor-3dof/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/quadrotor-3dof/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/quadrotor-3dof-router:7447", "--credentials",
              "/runs/quadrotor-3dof/credentials.json", "--standalone"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}
  quadrotor-3dof-supervisor:
    <<: *dqpid
    profiles: ["quadrotor-3dof"]
    command: ["run", "/runs/quadrotor-3dof/scenario.toml", "--out", "/runs/quadrotor-3dof",
              "--external", "--run-id", "quadrotor-3dof", "--connect",
              "tls/quadrotor-3dof-router:7447"]
    depends_on:
      quadrotor-3dof-prepare: {condition: service_completed_successfully}
      quadrotor-3dof-router: {condition: service_started}

# --- profile quadrotor-adapt: Quadrotor, 20 set points in 800 s, battery sag at 190 s, 300 ms ...
  quadrotor-adapt-prepare:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["run", "/opt/dqpid/scenarios/quadrotor-adapt.toml", "--out", "/runs/quadrotor-adapt",
              "--prepare", "--run-id", "quadrotor-adapt", "--connect",
              "tls/quadrotor-adapt-router:7447"]
  quadrotor-adapt-router:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "router", "--run", "quadrotor-adapt", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/quadrotor-adapt/credentials.json",
              "--standalone"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
  quadrotor-adapt-logger0:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "logger", "--run", "quadrotor-adapt", "--id", "logger0", "--scenario",
              "/runs/quadrotor-adapt/scenario.toml", "--out", "/runs/quadrotor-adapt", "--mode",
              "client", "--connect", "tls/quadrotor-adapt-router:7447", "--credentials",
              "/runs/quadrotor-adapt/credentials.json", "--standalone", "--meta-wait-s", "60.0"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
  quadrotor-adapt-replay0:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "replay", "--run", "quadrotor-adapt", "--id", "replay0", "--scenario",
              "/runs/quadrotor-adapt/scenario.toml", "--data-dir", "/runs/quadrotor-adapt/replay",
              "--mode", "client", "--connect", "tls/quadrotor-adapt-router:7447", "--credentials",
              "/runs/quadrotor-adapt/credentials.json", "--standalone"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
  quadrotor-adapt-plant0:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "plant", "--run", "quadrotor-adapt", "--id", "plant0", "--scenario",
              "/runs/quadrotor-adapt/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/quadrotor-adapt-router:7447", "--credentials",
              "/runs/quadrotor-adapt/credentials.json", "--standalone"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
  quadrotor-adapt-agent0:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["service", "agent", "--run", "quadrotor-adapt", "--id", "agent0", "--scenario",
              "/runs/quadrotor-adapt/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/quadrotor-adapt/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/quadrotor-adapt-router:7447", "--credentials",
              "/runs/quadrotor-adapt/credentials.json", "--standalone"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}
  quadrotor-adapt-supervisor:
    <<: *dqpid
    profiles: ["quadrotor-adapt"]
    command: ["run", "/runs/quadrotor-adapt/scenario.toml", "--out", "/runs/quadrotor-adapt",
              "--external", "--run-id", "quadrotor-adapt", "--connect",
              "tls/quadrotor-adapt-router:7447"]
    depends_on:
      quadrotor-adapt-prepare: {condition: service_completed_successfully}
      quadrotor-adapt-router: {condition: service_started}

# --- profile quadrotor-schedule: Quadrotor, 19 set points in 800 s and a 30 % thrust derating ...
  quadrotor-schedule-prepare:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["run", "/opt/dqpid/scenarios/quadrotor-schedule.toml", "--out",
              "/runs/quadrotor-schedule", "--prepare", "--run-id", "quadrotor-schedule",
              "--connect", "tls/quadrotor-schedule-router:7447"]
  quadrotor-schedule-router:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "router", "--run", "quadrotor-schedule", "--id", "router0", "--listen",
              "tls/0.0.0.0:7447", "--credentials", "/runs/quadrotor-schedule/credentials.json",
              "--standalone"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
  quadrotor-schedule-logger0:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "logger", "--run", "quadrotor-schedule", "--id", "logger0", "--scenario",
              "/runs/quadrotor-schedule/scenario.toml", "--out", "/runs/quadrotor-schedule",
              "--mode", "client", "--connect", "tls/quadrotor-schedule-router:7447",
              "--credentials", "/runs/quadrotor-schedule/credentials.json", "--standalone",
              "--meta-wait-s", "60.0"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
  quadrotor-schedule-replay0:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "replay", "--run", "quadrotor-schedule", "--id", "replay0", "--scenario",
              "/runs/quadrotor-schedule/scenario.toml", "--data-dir",
              "/runs/quadrotor-schedule/replay", "--mode", "client", "--connect",
              "tls/quadrotor-schedule-router:7447", "--credentials",
              "/runs/quadrotor-schedule/credentials.json", "--standalone"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
  quadrotor-schedule-plant0:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "plant", "--run", "quadrotor-schedule", "--id", "plant0", "--scenario",
              "/runs/quadrotor-schedule/scenario.toml", "--index", "0", "--agent-id", "agent0",
              "--mode", "client", "--connect", "tls/quadrotor-schedule-router:7447",
              "--credentials", "/runs/quadrotor-schedule/credentials.json", "--standalone"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
  quadrotor-schedule-agent0:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["service", "agent", "--run", "quadrotor-schedule", "--id", "agent0", "--scenario",
              "/runs/quadrotor-schedule/scenario.toml", "--index", "0", "--plant-id", "plant0",
              "--checkpoint-dir", "/runs/quadrotor-schedule/checkpoints/agent0", "--mode", "client",
              "--connect", "tls/quadrotor-schedule-router:7447", "--credentials",
              "/runs/quadrotor-schedule/credentials.json", "--standalone"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}
  quadrotor-schedule-supervisor:
    <<: *dqpid
    profiles: ["quadrotor-schedule"]
    command: ["run", "/runs/quadrotor-schedule/scenario.toml", "--out", "/runs/quadrotor-schedule",
              "--external", "--run-id", "quadrotor-schedule", "--connect",
              "tls/quadrotor-schedule-router:7447"]
    depends_on:
      quadrotor-schedule-prepare: {condition: service_completed_successfully}
      quadrotor-schedule-router: {condition: service_started}

volumes:
  runs: {}

networks:
  dqpid: {}

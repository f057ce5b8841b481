"""The MuJoCo plants and the plant-side low-level loop (no Zenoh here: the service wraps these).

- `mjcf`: versioned model files (models/husky_v1.xml, models/quadrotor_v1.xml) and loading.
- `simulator`: the `Simulator` protocol (command per tick in, `Reading` out) and shared helpers.
- `husky`, `quadrotor`: the two simulators, with their fixed command shaping and inner loops.
- `disturbance`: plant changes at their time, command delay and measurement noise.
- `loop`: `ControlLoop`, the 10 Hz incremental PID + filter on a plant, one learning step a call.
- `env`: `DqpidEnv`, the same loop as a Gymnasium environment (`env_config`: its default
  scenarios and options; `dqpid.envs` registers it as dqpid/Husky-v1 and dqpid/Quadrotor-v1).
- `tuning`: fixed-gain baselines (grid search, relay autotune) and their on-disk cache.
"""

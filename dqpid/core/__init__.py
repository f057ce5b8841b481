"""The pure Double Q-PID algorithm: PID, discretization, Double-Q, memory, replay, reward.

Depends on numpy and msgspec only; nothing here knows about Zenoh, MuJoCo or MCAP.

Modules:
- `params`: `AgentParams` (every learner constant and option) and the two presets;
- `pid`: the incremental PID per DOF and the measurement filter;
- `observation`: `StepObservation` (what the learner sees per step), `Transition`, `Hint`;
- `reward`: Gaussian (joint, per DOF), iae and rel step rewards, the settling band;
- `grid`: gain grids (additive, multiplicative) and the step / radius schedules by depth;
- `tables`: `Table` and `TableTree` (centroids, refinement, navigation);
- `nearest`: nearest-centroid search (the scan, and the sorted-axis index of large tables);
- `qlearning`: the van Hasselt / cross-max / single updates and greedy selection;
- `exploration`: the ε schedule, its reset modes and the ε-greedy draw;
- `memory`: temporal memory and invariance detection;
- `oscillation`: the oscillation guard's detector of sustained limit cycles per DOF;
- `guard`: the no-harm guard's incumbent gains, step score, revert and promotion;
- `replay`: the bounded replay buffer and its deterministic minibatch draw;
- `learner`: one sub-learner (a tree over some gains with its memory and streams);
- `agent`: `Agent` (act / observe / learn), `AgentStatus`, `LearnReport`;
- `checkpoint`: `save_checkpoint` / `load_checkpoint` (one .npz, never pickled).
"""

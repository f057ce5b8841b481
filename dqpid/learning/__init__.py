"""The learning step, written once: what `dqpid sim` and the agent service both run.

- `ports`: what a step needs from outside (a replay, an outbox for its messages) as small
  Protocols, each with an in-memory implementation;
- `step`: `LearningStep`, observe → store → sample → learn → act, publishing the GainCommand and
  AgentStatus that a run records.
"""

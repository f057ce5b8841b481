"""The pure Double Q-PID algorithm: PID, discretization, Double-Q, memory, replay, reward.

Depends on numpy and msgspec only; nothing here knows about Zenoh, MuJoCo or MCAP.
"""

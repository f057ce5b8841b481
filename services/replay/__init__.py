"""The replay service: the fleet's shared experience replay memory (protocol §5).

- `store`: per-source FIFOs with a global bound and the deterministic minibatch draw (pure).
- `segments`: append-only, checksummed segment files and their recovery (files, no Zenoh).
- `service`: `main(argv)`, the Zenoh adapter (`python -m dqpid.services.replay`).
"""

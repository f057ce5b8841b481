"""The logger service: every message of a run into MCAP (`python -m dqpid.services.logger`).

- `service`: `main(argv)`, the subscription on `dqpid/<run>/**` around
  `dqpid.recording.McapRecorder` (metadata wait, flushing, finish on every exit path, counts).
"""

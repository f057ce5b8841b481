"""`dqpid bench`: the system's performance, measured side by side in one run.

Every figure compares our path with its floor or reference on the same machine in the same run:
the distributed lockstep run against the in-process run of the same scenario, a Zenoh round trip
against a raw TCP echo, the replay service against the in-process buffer, the logger against the
mcap library writing the same messages, and the agent's learning step across table sizes.
Timing claims live here (and in the docs it writes), never in tests.

Invariants:
- Every key in `runner.KEYS` is present and finite in the result of every mode (`--quick` only
  shrinks the sample sizes, it never leaves a measurement out).
- Helper processes are started with `python -m` (fork + exec, no pickling) on loopback
  endpoints and are always stopped on the way out.
"""

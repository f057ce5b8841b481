"""DQPID: Double Q-PID, online reinforcement-learning tuning of PID controllers.

`dqpid.core` is the pure algorithm (numpy only). `dqpid.schemas` holds every wire message and
the scenario config, `dqpid.services` the processes that run it over Zenoh.
"""

__version__ = "0.1.0"

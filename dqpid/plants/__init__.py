"""The plants: MuJoCo simulators, their models, the 10 Hz PID loop, plant changes, tuning and the
Gymnasium env. Usable with no bus at all; `dqpid.services.plant` only connects a loop to Zenoh.
"""

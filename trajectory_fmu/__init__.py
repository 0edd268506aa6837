"""Trajectory FMU: a rest-to-rest straight-line motion as a co-simulation FMU.

:mod:`trajectory_fmu.profile` holds the math (plain numpy); ``trajectory_fmu_slave.py`` is the
pythonfmu slave script (class ``Trajectory``) built into ``Trajectory.fmu`` by ``cdpr-fcn build``.
"""

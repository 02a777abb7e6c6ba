"""What a session drives: the simulator, or a Scenario's controller run on the real robots.

The loop on the robots (:class:`RobotLoop`) sits here, above the drivers in
:mod:`robot.hardware` and beside the simulator it shares the Scenario, the
reference encoding and the Trace with; so ``sim -> robot`` is the only
direction between the two packages.
"""

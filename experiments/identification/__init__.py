"""Identification of the robot's parameters from its own logs.

* :mod:`.logs` reads a trace CSV (``mmlab run`` / REST) or any CSV with time,
  positions and commanded torques, and refuses bad input naming what is wrong;
* :mod:`.filtering` gives velocity and acceleration by a zero-phase filter;
* :mod:`.regressor` builds the arm's joint-torque regressor (pinocchio) with
  armature, viscous and Coulomb friction columns, and its base parameters;
* :mod:`.arm` and :mod:`.base` solve for the parameters with standard errors;
* :mod:`.excitation` generates optimal Fourier excitation trajectories;
* :mod:`.report` writes the params overlay YAML, the report and the plots.
"""

from experiments.identification.identify import IdentificationResult, identify_logs

__all__ = ["IdentificationResult", "identify_logs"]

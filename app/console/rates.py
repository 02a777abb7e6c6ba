"""How often the console sends each tab its live data (imported by the server process too: no viser here)."""

PUBLISH_HZ = 20.0
"""Scene updates per second to each tab (the robot, the ghost, the camera following the base)."""
PLOT_HZ = 5.0
"""Plot, status line and torque table updates per second to each tab. Each plot update resends the whole
run's plot data (viser's uPlot has no append); at this rate a 30 s run across a 400 px plot grows by about
3 px per update."""

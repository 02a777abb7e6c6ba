"""The two plants a session drives: the simulator (:mod:`.sim_plant`) and the robots (:mod:`.robot_plant`)."""

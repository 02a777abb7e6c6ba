"""Robot side of the lab: parameters, description (URDF), dynamics models, drivers."""

"""The simulated robot: the MuJoCo plant, the walker, pushes, the scene, offscreen rendering and its
GL set-up."""

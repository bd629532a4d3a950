"""A rigid-body quadrotor in MuJoCo MJX (`navjax.mjx.quadrotor`): the physical dynamics
backend that a policy trained on the kinematic model is to be checked on."""

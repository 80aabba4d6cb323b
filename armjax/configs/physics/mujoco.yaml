# @package env
# MuJoCo C (mujoco.batch.Batch on all cores) stepped from inside the compiled loop
physics: mujoco

# python train.py env=arm_reach [group=option ...] [key=value ...]
defaults:
  # _self_ first: a task's env config may set run-level keys (the obstacle
  # tasks set their own total_env_steps) and override the curriculum and ppo
  # defaults, which Hydra allows only for groups listed before it; the
  # command line still overrides everything
  - _self_
  - curriculum: none
  - ppo: arm_reach
  - env: arm_reach
  - physics: auto
  - action_space: continuous
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

seed: 0
total_env_steps: 1.5e6
run_name: null          # default: <env>-<date>-<time>
runs_dir: runs
resume: null            # runs/<name>: continue that run from its last checkpoint
init_from: null         # runs/<name>: start from its parameters and normalizer
chunk_iterations: 10    # PPO iterations per compiled host call
checkpoint_every: 50    # iterations (rounded up to whole chunks)
eval_episodes: 1000     # final evaluation episodes (0: none)
eval_seed: 12345
video: false            # write runs/<name>/video.mp4 at the end
# JAX persistent compilation cache (null: off); $ARMJAX_COMPILE_CACHE moves it
compile_cache: '${oc.env:ARMJAX_COMPILE_CACHE,"~/.cache/armjax/jax"}'
progress: true
# data-parallel over devices: 'all' (every device of every process) or a
# count; ppo.num_envs is the whole run's, split evenly over the devices
devices: all
# JAX's multi-host runtime: one `python train.py ... distributed.enabled=true`
# per host, run_name set, runs_dir on storage every host shares. Unset
# fields come from the cluster's environment (SLURM, Open MPI, ...)
distributed:
  enabled: false
  coordinator_address: null   # host:port of process 0
  num_processes: null
  process_id: null

hydra:
  run:
    dir: .
  output_subdir: null

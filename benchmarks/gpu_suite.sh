#!/usr/bin/env bash
# The GPU figures of the issues, on one GPU, by section (default: all, in order):
#   bash benchmarks/gpu_suite.sh                 # everything
#   bash benchmarks/gpu_suite.sh env obstacles   # only those two sections
#   env:        env throughput (chain and MJX) at 4096/16384/65536 envs, with compile time
#   train:      end-to-end training throughput at 16384/65536 against a bare
#               MJX rollout of the same env
#   solve:      time-to-98% on arm_reach, cold and with a warm compilation
#               cache (fresh processes)
#   obstacles:  `python train.py env=arm_reach_obstacles` timed whole, then
#               1000 held-out scenes, seeds $OBSTACLE_SEEDS (default "0 1")
#   brax:       armjax vs Brax PPO, both on MJX, at 4096 and 16384 envs
#   workspace:  `python train.py env=arm_reach_workspace` timed whole, then its
#               1000 held-out pairs, seeds $WORKSPACE_SEEDS (default "0 1")
#   profile:    where a start spends its time (benchmarks/profile.py), cold and
#               warm, for arm_reach and arm_reach_workspace
#   arms:       arm_reach_workspace on each other shipped arm (extra overrides:
#               $ARM_OVERRIDES), then the planner-guided stack on the Panda
set -euo pipefail
export PYTHONUNBUFFERED=1
# the parent of --cold-warm must not take the GPU's memory from its children
export XLA_PYTHON_CLIENT_PREALLOCATE=false
sections=("$@")
[ ${#sections[@]} -eq 0 ] && sections=(env train solve obstacles brax workspace profile arms)
for section in "${sections[@]}"; do
  case "$section" in
    env) python benchmarks/env_throughput.py --backends chain mjx --envs 4096 16384 65536 --repeats 3 ;;
    train) python benchmarks/train_throughput.py --backends chain mjx --envs 16384 65536 --repeats 3 --no-raw ;;
    solve) python benchmarks/time_to_solve.py --physics mjx --num-envs 16384 --minibatches 16 --seeds 0 1 2 --cold-warm ;;
    # shellcheck disable=SC2086  # a list of seeds
    obstacles) python benchmarks/obstacles.py --seeds ${OBSTACLE_SEEDS:-0 1} --timeout 300 ;;
    brax)
      tag=$(python -c 'from benchmarks.common import machine_tag; print(machine_tag())')
      python benchmarks/compare_brax.py --envs 16384 --armjax-budget 60 --brax-budget 150 --tag "$tag-16384"
      python benchmarks/compare_brax.py --envs 4096 --armjax-budget 60 --brax-budget 100 --tag "$tag-4096" ;;
    # shellcheck disable=SC2086  # a list of seeds
    workspace) python benchmarks/obstacles.py --env arm_reach_workspace --seeds ${WORKSPACE_SEEDS:-0 1} --timeout 900 ;;
    profile)
      for task in arm_reach arm_reach_workspace; do
        python benchmarks/profile.py --env "$task" --whole cold-warm --repeats 3 --timeout 900
      done ;;
    arms)
      tag=$(python -c 'from benchmarks.common import machine_tag; print(machine_tag())')
      for robot in ur5e panda; do
        # shellcheck disable=SC2086  # a list of overrides
        python benchmarks/obstacles.py --env arm_reach_workspace --seeds 0 --timeout 900 --tag "$robot-$tag" \
          -- robot=$robot ${ARM_OVERRIDES:-}
      done
      python benchmarks/stack.py --seeds 0 --workers "$(nproc)" --robot panda ;;
    *) echo "gpu_suite.sh: unknown section '$section' (choose from: env train solve obstacles brax workspace profile arms)" >&2
       exit 2 ;;
  esac
done

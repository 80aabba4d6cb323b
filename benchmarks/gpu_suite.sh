#!/usr/bin/env bash
# The GPU figures of the foundation, PPO and benchmark issues, on one GPU:
#   bash benchmarks/gpu_suite.sh
# env throughput (MJX) at 4096/16384/65536 envs; end-to-end training
# throughput at 16384/65536 against a bare MJX rollout of the same env;
# time-to-98% on arm_reach, cold and with a warm compilation cache (fresh
# processes); armjax vs Brax PPO, both on MJX, at 4096 and 16384 envs.
set -euo pipefail
export PYTHONUNBUFFERED=1
# the parent of --cold-warm must not take the GPU's memory from its children
export XLA_PYTHON_CLIENT_PREALLOCATE=false
python benchmarks/env_throughput.py --backends mjx --envs 4096 16384 65536 --repeats 3
python benchmarks/train_throughput.py --backends mjx --envs 16384 65536 --repeats 3 --no-raw
python benchmarks/time_to_solve.py --physics mjx --num-envs 16384 --minibatches 16 --seeds 0 1 2 --cold-warm
tag=$(python -c 'from benchmarks.common import machine_tag; print(machine_tag())')
python benchmarks/compare_brax.py --envs 16384 --armjax-budget 60 --brax-budget 150 --tag "$tag-16384"
python benchmarks/compare_brax.py --envs 4096 --armjax-budget 60 --brax-budget 100 --tag "$tag-4096"

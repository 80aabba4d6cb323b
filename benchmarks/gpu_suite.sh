#!/usr/bin/env bash
# The GPU figures of the foundation and PPO issues, in one go, on one GPU:
#   bash benchmarks/gpu_suite.sh
# env throughput (MJX) at 4096/16384/65536 envs, end-to-end training
# throughput at 16384/65536 (with a bare MJX rollout of the same env as the
# reference), and time-to-98% on arm_reach, cold and with a warm cache.
set -euo pipefail
export PYTHONUNBUFFERED=1
python benchmarks/env_throughput.py --backends mjx --envs 4096 16384 65536 --repeats 3
python benchmarks/train_throughput.py --backends mjx --envs 16384 65536 --repeats 3 --no-raw
python benchmarks/time_to_solve.py --physics mjx --num-envs 16384 --minibatches 16 --seeds 0 1 2 --cold-warm

# The episode pool's size on configs/generalist-ring.yaml: 8 chunks (128k steps) with the
# pool of 512 and of 96, in turn, twice; the compilation cache on (the first round
# compiles, the second loads). Then: python results/speed/pool-size/chunks.py
cd "$(dirname "$0")/../../.."
for r in 1 2; do for p in 512 96; do
  .venv/bin/python -m navjax.train --config configs/generalist-ring.yaml train.total_env_steps=128000 \
    train.reset_pool=$p train.eval_episodes=0 run_dir=results/speed/pool-size name=p$p-r$r
done; done

#!/usr/bin/env bash
# A pytest process's exit after 56 tests, with Python's own exit and with the tests'
# freeze (tests/conftest.py), in turn: bash results/speed/exit/pytest_exit.sh
cd "$(dirname "$0")/../../.."
for v in 0 1 0 1; do
  PYTHONPATH=results/speed/exit NAVJAX_TEST_EXIT_FREEZE=$v .venv/bin/python -m pytest \
    tests/agents tests/env/test_lidar.py -p end_plugin -p no:xdist -o addopts="" -q | tail -1
  e=$(date +%s.%N)
  python3 -c "print('NAVJAX_TEST_EXIT_FREEZE=$v: exit', round($e - float(open('/tmp/navjax-pytest-end-main.txt').read()), 2), 's')"
done
NAVJAX_COMPILATION_CACHE=0 .venv/bin/python -c "from navjax.xla import matmul_gflops; print('matmul', round(matmul_gflops()), 'GFLOP/s')"

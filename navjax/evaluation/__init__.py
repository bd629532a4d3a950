"""Evaluation: rollouts of a policy, their figures, suites of stored episodes, tables
and figures."""

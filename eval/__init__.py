"""Evaluation: the paper's metrics, protocols (Case I-III), tables and figures.

    python -m eval --quick          # a few seeds, prints the Markdown table
    python -m eval --out results/   # full run: table, CSV, JSON, figures
    import tunnelflight.eval; rows = tunnelflight.eval.evaluate(policy, cases=("case1",), seeds=3)   # any policy
"""

from tunnelflight.eval.api import evaluate

__all__ = ["evaluate"]

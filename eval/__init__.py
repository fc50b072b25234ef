"""Evaluation: the paper's metrics, protocols (Case I-III), tables and figures.

    python -m eval --quick          # a few seeds, prints the Markdown table
    python -m eval --out results/   # full run: table, CSV, JSON, figures
"""

"""One module per CLI command group; each exposes Typer commands registered in cli.py.

Command modules import heavy dependencies (cvxpy, cflib, rerun) inside the
command body so that ``groundstation --help`` stays fast.
"""

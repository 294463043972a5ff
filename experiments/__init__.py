"""The paper's and the project's experiments, one script each (``python experiments/<name>.py --help``).

Each script is also an importable module (``from experiments import oracle_quality``) so that the
tests measure exactly what the experiment reports without executing a file by path; run from the
repository root (the tests' working directory), where ``experiments`` is importable.
"""

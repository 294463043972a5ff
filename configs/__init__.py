"""The main job's Hydra configs (``snn-cl-run``), shipped inside the package as ``snn_cl.configs``.

The source is the top-level ``configs/`` folder of the repository (pyproject.toml maps it here); the
app finds it with :func:`importlib.resources.files` (:data:`snn_cl.app.CONFIG_DIR`).
"""

"""``python -m snn_cl``: the main job (the same Hydra application as ``snn-cl-run``, :mod:`snn_cl.cli.run`)."""

from snn_cl.cli.run import main

if __name__ == "__main__":
    main()

"""``python -m snn_cl``: the main job (the same Hydra application as ``snn-cl-run``)."""
from snn_cl.app import main

if __name__ == "__main__":
    main()

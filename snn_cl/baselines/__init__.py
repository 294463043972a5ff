"""The CNN baselines of the paper's comparison (sec. ``expres``, Fig. ``comparefin``): offline-trained
SqueezeNet-style detectors on RGB frames and on DVS frames, with the SNN's ~500 KB weight budget.

* :mod:`.squeezenet` — the network (torchvision's Fire modules, cut to ~500 KB; what was cut and why);
* :mod:`.centernet` — its head: centre-heatmap targets, CenterNet's loss, decoding to scored boxes;
* :mod:`.frames` — RGB and DVS frames of a sequence at the SNN's input size, normalised with the
  training sequence's statistics;
* :mod:`.train` — offline training (shuffled epochs, fixed schedule, checkpoint/resume), on-line
  fine-tuning over a learning sequence (one unshuffled pass at a fixed budget of gradient steps per
  second of the stream), saving and loading, and testing into score-filled attention maps that the
  SNN's scorer reads.

Room: above ``events`` and ``eval`` (it reads sequences' frames and events and writes attention
maps), below ``learn``, whose protocol runs it fold by fold like the SNN
(:func:`snn_cl.learn.protocol.run_baseline_fold`).
"""

from .centernet import centernet_loss, centernet_targets, decode, gaussian_radius
from .frames import MODALITIES, FrameSet, Normaliser, dvs_frames, frame_set, rgb_frames
from .squeezenet import SqueezeCenterNet, squeeze_centernet
from .train import (
    BASELINE_CONSTRAINTS,
    BaselineConfig,
    TrainedBaseline,
    finetune_online,
    load_baseline,
    predict_boxes,
    save_baseline,
    score_filled_maps,
    train_baseline,
)

__all__ = [
    "SqueezeCenterNet",
    "squeeze_centernet",
    "gaussian_radius",
    "centernet_targets",
    "centernet_loss",
    "decode",
    "FrameSet",
    "Normaliser",
    "rgb_frames",
    "dvs_frames",
    "frame_set",
    "MODALITIES",
    "BaselineConfig",
    "BASELINE_CONSTRAINTS",
    "TrainedBaseline",
    "train_baseline",
    "finetune_online",
    "save_baseline",
    "load_baseline",
    "predict_boxes",
    "score_filled_maps",
]

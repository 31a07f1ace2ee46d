"""Training, ONNX export and mAP of the project's own 2-D detector (``aprebot train detector``).

Works on data-set folders rendered by :mod:`aprebot_sim.tools.detector_data` (``meta.json`` and
``shard-*.npz``; the format is documented there) and never imports the simulator; torch is
imported on first use. One concept a module: :mod:`.data` (the data set), :mod:`.augment`
(letterbox and augmentation, px), :mod:`.model` (the network, 384×224 px input),
:mod:`.loss` (targets and loss), :mod:`.loop` (training and the whole command), :mod:`.export`
(ONNX and its metadata), :mod:`.score` (mAP@0.5, recall), :mod:`.latency` (ms on one core),
:mod:`.card` (the model card) and :mod:`.init` (starting from an existing model or a checkpoint).
:mod:`.finetune` (``aprebot train detector-finetune``: the shipped model fine-tuned on
motion-blurred fast movers) renders through the simulator and is not imported here.
"""

from aprebot.train.detector.augment import letterbox_params, prepare
from aprebot.train.detector.card import model_card, model_card_path, write_model_card
from aprebot.train.detector.data import DetectionSet, concat, load_dataset
from aprebot.train.detector.export import export_onnx, write_metadata
from aprebot.train.detector.init import freeze_batchnorm, init_from, load_onnx_weights
from aprebot.train.detector.latency import format_latency, latency_images, measure_latency
from aprebot.train.detector.loop import train_detector, train_model
from aprebot.train.detector.loss import LEVEL_RANGES, TOPK, TRAIN_MIN_AREA_PX, TRAIN_MIN_SIDE_PX, assign_targets, \
    detection_loss
from aprebot.train.detector.model import IMGSZ_WH, LOG_WH_MAX, STRIDES, TinyYolo
from aprebot.train.detector.score import IGNORE_REGION_PX, IOU_MATCH, MIN_BOX_AREA_PX, MIN_BOX_SIDE_PX, \
    average_precision, evaluate_model, format_score, is_ignored, recall_at, score_detections

__all__ = ["IMGSZ_WH", "STRIDES", "MIN_BOX_SIDE_PX", "MIN_BOX_AREA_PX", "IGNORE_REGION_PX", "DetectionSet",
           "load_dataset", "concat", "init_from", "load_onnx_weights", "freeze_batchnorm", "recall_at", "TinyYolo", "train_model", "export_onnx", "write_metadata",
           "evaluate_model", "score_detections", "average_precision", "is_ignored", "measure_latency", "latency_images",
           "train_detector", "model_card_path", "format_score", "format_latency"]

"""What the PPO-trained models share: the resumable PPO loop (:mod:`.ppo`), the checked ONNX export
of an actor (:mod:`.export`) and the learning-curve plot (:mod:`.curve`). Imported by
:mod:`aprebot.train.reflex` and :mod:`aprebot.train.omni`; it imports neither."""

"""Training of the experts.

``ecnn.train.experts`` (the loops, single process or DDP), ``ecnn.train.examples`` (training
examples as the experts' adapters see them), ``ecnn.train.targets`` (GG-CNN target maps),
``ecnn.train.validate`` (metrics), ``ecnn.train.checkpoint`` (safetensors model files and
checkpoints). Nothing is imported here, so ``ecnn.train.checkpoint`` stays cheap to import.
"""

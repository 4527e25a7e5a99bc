"""CIG-SAC training (the only subpackage that imports torch, and only in the modules that need it).

- :mod:`fieldste.learn.config`: the training config (Table II defaults), no torch
- :mod:`fieldste.learn.replay`: replay buffer and minibatch, no torch
- :mod:`fieldste.learn.collector`: the env process (numpy actor), no torch
- :mod:`fieldste.learn.nets`, :mod:`fieldste.learn.sac`: networks and the SAC + curiosity update (eq. 15-18, 24-28)
- :mod:`fieldste.learn.trainer`: two-process training with checkpoints; :mod:`fieldste.learn.export`: ONNX
"""

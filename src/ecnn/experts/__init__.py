"""Grasp experts: ``create(name, weights=...)`` builds GG-CNN, GG-CNN-RGB, GQ-CNN or GR-ConvNet.

An expert is input adapter -> torch module -> output adapter; ``expert.score(observation,
grasps)`` gives one quality in [0, 1] per grasp, and generative experts also
``expert.propose(observation, k)``. Add your own network with :func:`register`.
"""

from ecnn.experts.adapters import (
    GraspCropAdapter,
    ImageAdapter,
    ImageTransform,
    NetworkInput,
    SoftmaxReadout,
)
from ecnn.experts.base import Expert, GenerativeExpert, InputAdapter, OutputAdapter
from ecnn.experts.maps import GraspMaps, MapReadout
from ecnn.experts.registry import (
    Weights,
    available,
    bundled_weights,
    create,
    load_state,
    register,
    save_weights,
    unregister,
)

__all__ = [
    "Expert",
    "GenerativeExpert",
    "GraspCropAdapter",
    "GraspMaps",
    "ImageAdapter",
    "ImageTransform",
    "InputAdapter",
    "MapReadout",
    "NetworkInput",
    "OutputAdapter",
    "SoftmaxReadout",
    "Weights",
    "available",
    "bundled_weights",
    "create",
    "load_state",
    "register",
    "save_weights",
    "unregister",
]

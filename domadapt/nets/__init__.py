"""Network architectures: the CycleGAN generator and discriminator, and the MDI invariant model.

See :mod:`domadapt.nets.cyclegan` (Zhu et al., ICCV 2017) and :mod:`domadapt.nets.invariant` (Han et al.,
ICRA 2020) for the papers each follows.
"""

from domadapt.nets.cyclegan import (CheckpointLevel, InstanceNorm2d, NLayerDiscriminator, ReflectionPad2d, ResnetBlock,
                                    ResnetGenerator, get_norm_layer, init_weights, keep_grad_channels_last,
                                    set_checkpointing)
from domadapt.nets.invariant import InvariantModel, self_abstraction, whiten

__all__ = [
    "CheckpointLevel",
    "InstanceNorm2d",
    "InvariantModel",
    "NLayerDiscriminator",
    "ResnetBlock",
    "ResnetGenerator",
    "ReflectionPad2d",
    "set_checkpointing",
    "get_norm_layer",
    "init_weights",
    "keep_grad_channels_last",
    "self_abstraction",
    "whiten",
]

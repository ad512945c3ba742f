"""Segmentation networks used as task heads: MFNet and two SegNets.

* :class:`MFNet` — the multi-spectral fusion network of Ha et al., "MFNet: Towards real-time semantic
  segmentation for autonomous vehicles with multi-spectral scenes", IROS 2017, as the authors' PyTorch code
  (``haqishen/MFNet-pytorch``, ``model/MFNet.py``) builds it: 736,275 parameters for 9 classes.
* :class:`SegNet` — the narrow SegNet that the same code trains as the paper's baseline
  (``model/SegNet.py``): 1,982,523 parameters for 9 classes and that code's default 4 input channels.
* :class:`SegNetVGG16` — the original SegNet of Badrinarayanan, Kendall, Cipolla, "SegNet: A deep convolutional
  encoder-decoder architecture for image segmentation", TPAMI 2017: the 13 convolutions of VGG16 with batch norm,
  a mirrored decoder that upsamples with the encoder's max-pooling indices, and a 3x3 classifier convolution, as
  in the authors' Caffe model (``alexgkendall/SegNet-Tutorial``, ``Models/segnet_train.prototxt``).

Every network maps images (N, in_channels, H, W) to logits (N, num_classes, H, W) for any H and W: an input whose
sides are not multiples of the net's total stride (16 for MFNet, 32 for the SegNets) is padded at the bottom and
right by **replicating** its last row and column up to the next multiple, and the logits are cropped back, so an
image never meets a black frame the net did not see in training. Sizes that are already multiples (480x640,
96x128) run unpadded, exactly as the official code runs them.

The names of the parameters of :class:`MFNet` and :class:`SegNet` are those of the official PyTorch code, so a
state dict saved by it (such as its released ``weights/MFNet/final.pth``) loads into these classes unchanged, and
both then compute exactly what the official modules compute, in training and in eval mode.

:func:`prepare_for_inference` returns a copy for eval-mode inference: batch norms folded, activations in place,
on CPU each convolution fused with its activation in one oneDNN primitive, and MFNet rewritten into an equivalent
form that moves less memory. With ``dtype=torch.bfloat16, channels_last=True`` (on CPUs with AMX) that is the fast
path ``benchmarks/segmentation.py`` measures against the official code.

Where each lives: :mod:`.blocks` (:class:`ConvBNAct`, the heads' common base), :mod:`.mfnet`, :mod:`.segnet`,
:mod:`.inference` (:func:`prepare_for_inference`); this module names them all and declares the ``domadapt.heads`` group.
"""

from __future__ import annotations

from domadapt.plugin import PluginGroup

from .blocks import ConvBNAct, fused_conv_available
from .inference import prepare_for_inference
from .mfnet import MFNet, MiniInception
from .segnet import SegNet, SegNetVGG16

__all__ = ["MFNet", "SegNet", "SegNetVGG16", "ConvBNAct", "MiniInception", "prepare_for_inference",
           "SEGMENTATION_NETS", "fused_conv_available"]

# The entry-point group of the heads, which this distribution declares (an entry point of ``domadapt.groups``).
HEADS = PluginGroup("Head plugins", "named in a task's options (`segmentation`'s `net`)")

SEGMENTATION_NETS = {"mfnet": MFNet, "segnet": SegNet, "segnet_vgg16": SegNetVGG16}

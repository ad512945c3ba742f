"""domadapt-segmentation: semantic segmentation across sensors (RGB -> thermal) for domadapt.

The task ``segmentation`` trains a segmentation head (MFNet, SegNet) on labelled source images — raw, translated or
invariant — and scores it on target images with metrics from one accumulated confusion matrix (per-class accuracy,
class average, IoU, mIoU), as in the MDI paper's Table II.
"""

__version__ = "0.1.0"

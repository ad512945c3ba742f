# The embedded segmentation default: synthetic driving scenes (version v4), offline, sized for a 2-core CPU.
# This is a stand-in for the MDI paper's MFNet protocol (recipes/mfnet_segmentation.yaml), not that protocol:
#   source (A): the RGB renderings of the synthetic driving scenes (day and night), with their pixel labels;
#   target (B): the thermal renderings of the same kind of scenes: temperatures per material and object, scenes
#               near thermal crossover, unlabeled warm and cool patches, the air's attenuation, a microbolometer of
#               half the image's pixels a side with noise, blur and automatic gain (docs/segmentation_data.md).
# Version v4 was calibrated on the rows without a learner and then frozen before any learner ran on it; the v1
# tables were measured with recipes/segmentation_embedded_v1.yaml.
# The invariance learner trains on random crops of the train scenes (no labels used, domains sampled
# independently); the segmentation heads train on the source train scenes at their native 96 x 128 and are scored
# on the target test scenes (all, day, night). The method and losses are the paper's (Eq. 6, lambdas
# 1 / 0.1 / 0.1, cycle 10, LSGAN, pool 50) with reduced nets.
# The heads use the MFNet code's optimiser (SGD 0.01, momentum 0.9, weight decay 5e-4, batch 8, flips and crops)
# with its decay per step: the code decays 0.95 an epoch of 98 steps; an epoch here is 24 steps (192 train
# scenes), so lr_decay is 0.95^(24/98) = 0.987517. Each head holds out the last 20 % of its train scenes, keeps
# the epoch of best held-out mIoU and stops once that has not improved for 10 epochs, within 40 (MFNet is still
# improving slowly there: docs/segmentation_data.md has the curves). The learner holds out the last 10 % of each
# domain's train scenes, validates its weighted cycle, domain and SSIM terms after every epoch and stops once they
# have not improved for 2 validations, within 6 epochs. The README's command runs a reduced schedule (3 learner
# epochs, 8 head epochs). Nothing here was chosen by looking at the test scenes' results.
name: segmentation_embedded
seed: 0
data:
  source: {name: synthetic_driving, modality: rgb, version: v4}
  target: {name: synthetic_driving, modality: thermal, version: v4}
  image_size: [64, 96]
  load_size: [96, 128]      # the scenes' native size: crops at the scale the heads see
  flip: true
  channels: 3
method:
  name: mdi
  ngf: 32
  nef: 32
  ndf: 32
  n_blocks: 6
  invariant_blocks: 6
  n_layers_d: 3
losses:
  adversarial: {weight: 1.0, mode: lsgan, pool_size: 50}
  cycle: {weight: 10.0}
  domain: {weight: 1.0}
  ssim_disc: {weight: 0.1}
  triplet_divs: {weight: 0.1, margin: 1.0}
train:
  epochs: 6
  decay_epochs: 3
  batch_size: 4
  lr: 2.0e-4
  beta1: 0.5
  device: auto
  precision: auto
  channels_last: true
  val_fraction: 0.1
  validate_every: 1
  patience: 2
  checkpoint_every: 200
  sample_every: 200
  log_every: 25
task:
  name: segmentation
  net: mfnet
  protocols: [source_only, adapted, target_only]
  epochs: 40
  val_fraction: 0.2
  patience: 10
  batch_size: 8
  lr: 0.01
  lr_decay: 0.987517        # the MFNet code's 0.95 per 98 steps, at 24 steps an epoch
  test_splits: [test, test_day, test_night]
  encode_size: native

# The embedded segmentation run on version v1 of the synthetic driving scenes (the wide lens, v1's thermal
# rendering): the recipe docs/results.md's v1 tables were measured with, kept as it was
# (recipes/segmentation_embedded.yaml is the v4 default). A stand-in for the MDI paper's MFNet protocol
# (recipes/mfnet_segmentation.yaml), not that protocol:
#   source (A): the RGB renderings of the synthetic driving scenes (day and night), with their pixel labels;
#   target (B): the thermal-like renderings of the same kind of scenes (warm cars and people, cool background).
# The method and losses are the paper's (Eq. 6, lambdas 1 / 0.1 / 0.1, cycle 10, LSGAN, pool 50) with reduced nets;
# the heads use the MFNet code's optimiser with its decay per epoch of the stand-in's 24 steps. The learner stops on
# its held-out terms within 6 epochs, each head keeps its best held-out epoch within 12 (patience 4). Nothing here
# was chosen by looking at the test scenes' results.
name: segmentation_embedded_v1
seed: 0
data:
  source: {name: synthetic_driving, modality: rgb, version: v1}
  target: {name: synthetic_driving, modality: thermal, version: v1}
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
  epochs: 12
  val_fraction: 0.2
  patience: 4
  batch_size: 8
  lr: 0.01
  lr_decay: 0.95
  test_splits: [test, test_day, test_night]
  encode_size: native

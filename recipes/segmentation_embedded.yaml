# The embedded segmentation default: synthetic driving scenes, offline, sized for a 2-core CPU.
# This is a stand-in for the MDI paper's MFNet protocol (recipes/mfnet_segmentation.yaml), not that protocol:
#   source (A): the RGB renderings of the synthetic driving scenes (day and night), with their pixel labels;
#   target (B): the thermal-like renderings of the same kind of scenes (warm cars and people, cool background).
# The invariance learner trains on random crops of the train scenes (no labels used, domains sampled
# independently); the segmentation heads train on the source train scenes at their native 96 x 128 and are scored
# on the target test scenes (all, day, night). The method and losses are the paper's (Eq. 6, lambdas
# 1 / 0.1 / 0.1, cycle 10, LSGAN, pool 50) with reduced nets and a short schedule; the heads use the MFNet code's
# schedule with fewer epochs. Nothing here was chosen by looking at the test scenes' results.
name: segmentation_embedded
seed: 0
data:
  source: {name: synthetic_driving, modality: rgb}
  target: {name: synthetic_driving, modality: thermal}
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
  epochs: 8
  decay_epochs: 4
  batch_size: 4
  lr: 2.0e-4
  beta1: 0.5
  device: auto
  precision: auto
  channels_last: true
  checkpoint_every: 200
  sample_every: 200
  log_every: 25
task:
  name: segmentation
  net: mfnet
  protocols: [source_only, adapted, target_only]
  epochs: 25
  batch_size: 8
  lr: 0.01
  lr_decay: 0.95
  test_splits: [test, test_day, test_night]
  encode_size: native

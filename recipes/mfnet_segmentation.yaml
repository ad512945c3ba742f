# The MDI paper's segmentation protocol on the MFNet dataset (Han et al., ICRA 2020, Sec. V-B and Table II):
# RGB images with their labels are the source, the paired thermal images the target (their labels are used only by
# the target-only upper bound). The invariance learner trains on the train split with the paper's place
# recognition settings (Eq. 6, lambdas 1 / 0.1 / 0.1, cycle 10, LSGAN, pool 50, batch 1, the official CycleGAN
# architectures, 200 epochs with the last 100 decaying) on random 256 x 256 crops of the native 480 x 640 images;
# the segmentation heads train and are scored at the native size with the MFNet code's schedule.
# The dataset goes under data.*.root in its published layout (docs/segmentation_data.md); offline with no files,
# fit stops with one line saying where they go.
name: mfnet_segmentation
seed: 0
data:
  source: {name: mfnet_rgbt, root: ~/datasets/mfnet, modality: rgb}
  target: {name: mfnet_rgbt, root: ~/datasets/mfnet, modality: thermal}
  image_size: [256, 256]
  load_size: [480, 640]      # no resizing: crops at the native scale the heads see
  flip: true
  channels: 3                # thermal is repeated to three channels, as for the place recognition protocol
method:
  name: mdi
  ngf: 64
  nef: 64
  ndf: 64
  n_blocks: 9
  invariant_blocks: 9
  n_layers_d: 3
losses:
  adversarial: {weight: 1.0, mode: lsgan, pool_size: 50}
  cycle: {weight: 10.0}
  domain: {weight: 1.0}
  ssim_disc: {weight: 0.1}
  triplet_divs: {weight: 0.1, margin: 1.0}
train:
  epochs: 200
  decay_epochs: 100
  batch_size: 1
  lr: 2.0e-4
  beta1: 0.5
  device: auto
  precision: auto
  channels_last: auto  # the faster layout here, measured before the first step
  checkpoint_every: 2000
  sample_every: 2000
  log_every: 100
task:
  name: segmentation
  net: mfnet
  protocols: [source_only, adapted, target_only]
  epochs: 100
  batch_size: 8
  optimizer: sgd
  lr: 0.01
  lr_decay: 0.95
  momentum: 0.9
  weight_decay: 5.0e-4
  flip: true
  crop_rate: 0.1
  test_splits: [test, test_day, test_night]
  encode_size: native
  convention: mfnet

# The MDI paper's place recognition protocol on the KAIST multispectral passes (Han et al., ICRA 2020, Sec. V):
# RGB captured at 9 AM is the reference map (1,332 images), thermal captured at 5 AM the queries (3,061 images),
# prepared as CSV passes (filename,x,y in metres) under data.*.root: docs/place_data.md says how.
# The paper's settings: 128 x 128 images, the official CycleGAN architectures (64 filters, 9 residual blocks),
# Eq. 6 with lambdas 1 / 0.1 / 0.1, cycle 10, LSGAN, pool 50, batch 1, 200 epochs (the last 100 decaying),
# DenseVLAD with K = 1,024 trained on the reference pass, both directions evaluated.
# Offline with no files, fit stops with one line saying where the CSVs go.
name: place_kaist
seed: 0
data:
  source: {name: kaist_multispectral, root: ~/datasets/kaist_mdi, pass_name: rgb_9am}
  target: {name: kaist_multispectral, root: ~/datasets/kaist_mdi, pass_name: thermal_5am}
  image_size: 128
  load_size: 143
  flip: false
  interpolation: bicubic   # the official CycleGAN code resizes with PIL bicubic
  channels: 3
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
  name: place_recognition
  descriptor: {name: densevlad, k: 1024}
  protocols: [raw, adapted]
  directions: [ab, ba]
  encode_size: 128

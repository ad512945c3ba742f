# USPS -> MNIST, the MDI paper's Table III experiment (Han et al., ICRA 2020), on the real datasets.
#
# Data: torchvision's MNIST (60,000 train / 10,000 test) and USPS (7,291 / 2,007), from data.*.root, downloaded
# there when the machine is online. Offline with no files, fit stops with one error saying where the files go.
# Method and losses: Eq. (6) with the paper's weights (lambda_0 = 1, lambda_1 = 0.1, lambda_2 = 0.1) and
# CycleGAN's cycle weight 10; the official CycleGAN architectures; batch 1; 200 epochs, the last 100 decaying.
# The paper gives no epoch length for digits; one epoch here is 2,000 unaligned pairs.
# Task: the self-ensembling digits classifier; source only / adapted / target only, last epoch reported.
name: usps_mnist
seed: 0
data:
  source: {name: usps, root: ~/.cache/domadapt/usps, download: true}
  target: {name: mnist, root: ~/.cache/domadapt/mnist, download: true}
  image_size: 32
  load_size: 36
  flip: false          # digits are not mirror-symmetric
  interpolation: bicubic   # the official CycleGAN code resizes with PIL bicubic
  channels: 1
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
  steps_per_epoch: 2000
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
  name: classification
  net: se
  epochs: 20
  batch_size: 64
  lr: 1.0e-3
  protocols: [source_only, adapted, target_only]
  repeats: 3            # heads per protocol (seeds seed, seed+1, seed+2); the table shows mean ± std

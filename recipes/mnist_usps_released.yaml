# MNIST -> USPS with the loss weights of the released MDII code (sejong-rcv/MDII, run/train.sh: loss_type
# En+SF, no_AA_BB) instead of the paper's. Differences from recipes/mnist_usps.yaml (see docs/fidelity.md):
#   - identity loss on, at lambda_identity * lambda_cycle = 0.5 * 10 = 5;
#   - the identity outputs G_IA(M(X_A)) are extra fakes for the discriminators, pushed to look real at 0.5;
#   - SSIM (Eq. 4) is computed and logged but never optimised (weight 0);
#   - the encoder terms are halved: domain 0.5, triplet 0.05, and the triplet distance is taken over the last
#     axis only (torch.nn.TripletMarginLoss on 4-D tensors);
#   - the invariant model M keeps Dropout(0.5) in its residual blocks (--no_dropout reaches only the generators).
name: mnist_usps_released
seed: 0
data:
  source: {name: mnist, root: ~/.cache/domadapt/mnist, download: true}
  target: {name: usps, root: ~/.cache/domadapt/usps, download: true}
  image_size: 32
  load_size: 36
  flip: false
  interpolation: bicubic   # the official CycleGAN code resizes with PIL bicubic
  channels: 1
method: {name: mdi, ngf: 64, nef: 64, ndf: 64, n_blocks: 9, invariant_blocks: 9, n_layers_d: 3, invariant_dropout: true}
losses:
  adversarial: {weight: 1.0, mode: lsgan, pool_size: 50, identity_fakes: 0.5}
  cycle: {weight: 10.0}
  identity: {weight: 5.0}
  domain: {weight: 0.5}
  ssim_disc: {weight: 0.0}
  triplet_divs: {weight: 0.05, margin: 1.0, distance: last_axis}
train:
  epochs: 200
  decay_epochs: 100
  steps_per_epoch: 2000
  batch_size: 1
  device: auto
  precision: auto
  channels_last: auto  # the faster layout here, measured before the first step
  checkpoint_every: 2000
  sample_every: 2000
  log_every: 100
task: {name: classification, net: se, epochs: 20, batch_size: 64, lr: 1.0e-3, repeats: 3}

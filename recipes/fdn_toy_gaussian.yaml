# FDN's linear-Gaussian toy (Tang et al., ICRA 2020; reference code dawnos/fdn-pr, config/gaussian_nd.yaml):
# synthetic data, not a dataset. Each domain is the linear_gaussian source (plugins/disentangle): x = P [s; a] with a
# 5-d place latent s distributed the same in every domain, a 5-d appearance latent a whose mean is the domain's,
# and one fixed random 64 x 10 projection P for all domains, served as 1 x 8 x 8 images. The disentanglement task
# reports the canonical correlation (test split, %) of FDN's place and appearance codes with s and with a.
#
# Run:  pip install -e plugins/disentangle && domadapt fit recipes/fdn_toy_gaussian.yaml --set train.threads=1
#       (87-190 s per run on one core of a shared 2-core CPU; 4,000 steps of 256 pairs)
#
# Measured (seeds 0, 1, 2, mean ± std; recipes/studies/fdn_toys.yaml runs these and the variants):
#   place code:      cc_place_latent 71.7 ± 4.2, cc_appearance_latent 53.4 ± 7.9
#   appearance code: cc_place_latent 54.2 ± 4.1, cc_appearance_latent 70.2 ± 5.0
# The target (place code >= 90 with s, <= 20 with a) is NOT reached with these two domains, and cannot be in
# general: d0 and d1 differ in one appearance direction only, and the other four are distributed exactly like
# place coordinates. The adversaries do remove that one direction from the place code (cc 17.7 ± 12.8, against
# 85.8 ± 16.9 for the autoencoder alone). With six domains (d0-d5, whose mean differences span all of a; the
# study's six_domains variant) the same settings give 99.5 ± 0.5 / 7.1 ± 3.6: the target is met.
#
# Settings: the reference's Adam betas (0.9, 0.999), weight decay 1e-5, batch 256 and discriminator lr = 2 x the
# autoencoder's; lr 1e-3 (reference 1e-4) and adversarial weights 1 (reference 1e-8) were chosen on the train
# split's validation part (task.evaluate_on=validation), never on test (plugins/disentangle/README.md).
name: fdn_toy_gaussian
seed: 0
data:
  image_size: 8
  channels: 1
  flip: false
  domains:
    d0: {name: linear_gaussian, domain: 0}
    d1: {name: linear_gaussian, domain: 1, appearance_std: 0.3}
method: {name: fdn, arch: linear, place_channels: 5, appearance_dim: 5}
losses:
  reconstruction: {weight: 1.0}
  appearance_compat: {weight: 1.0}
  place_domain: {weight: 1.0}
train:
  epochs: 100
  decay_epochs: 0
  batch_size: 256
  lr: 1.0e-3
  beta1: 0.9
  beta2: 0.999
  weight_decay: 1.0e-5
  discriminator: {lr: 2.0e-3}
  device: cpu
  log_every: 25
  sample_every: 0
  checkpoint_every: 1000
task: {name: disentanglement}

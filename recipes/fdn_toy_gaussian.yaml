# FDN's linear-Gaussian toy (Tang et al., ICRA 2020; reference code dawnos/fdn-pr, config/gaussian_nd.yaml):
# synthetic data, not a dataset. Each domain is the linear_gaussian source (plugins/disentangle): x = P [s; a] with a
# 5-d place latent s distributed the same in every domain, a 5-d appearance latent a whose law is the domain's,
# and one fixed random 64 x 10 projection P for all domains, served as 1 x 8 x 8 images. Two domains: d0 with the
# reference's appearance mean and spread (std 0.1), d1 with one mean coordinate moved by 0.4 and three times the
# spread (std 0.3), so a's law differs between the domains in every direction (with the mean alone, one direction
# differs and the other four are, in law, place coordinates: no method can tell them from s; the study's
# two_domains_mean_only row). The disentanglement task reports the canonical correlation (test split, %) of FDN's
# place and appearance codes with s and with a, and writes correlations.png.
#
# Run:  pip install -e plugins/disentangle && domadapt fit recipes/fdn_toy_gaussian.yaml --set train.threads=1
#       (87-97 s per run on one core of a 2-core CPU; 4,000 steps of 256 pairs)
#
# Measured (seeds 0, 1, 2, mean ± std; `domadapt study recipes/studies/fdn_toys.yaml`, row two_domains):
#   place code:      cc_place_latent 99.2 ± 0.4, cc_appearance_latent 10.0 ± 2.6   (target >= 90 / <= 20: met)
#   appearance code: cc_place_latent  8.3 ± 2.7, cc_appearance_latent 99.4 ± 0.4
# d1's spread of 0.3 was tried once on the train split's validation part (place 99.5 / 7.8, seed 0) before the
# test split was scored; nothing else was tuned for it.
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

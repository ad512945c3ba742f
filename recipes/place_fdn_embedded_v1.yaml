# FDN's place recognition protocol embedded on version v1 of the synthetic route (the photo facade), kept as
# docs/results.md's v1 Table 5 was measured (recipes/place_fdn_embedded.yaml is the v2 default): four appearance
# conditions, offline, sized for a 2-core CPU. A stand-in for Partitioned Nordland's four seasons (recipes/nordland_fdn.yaml), not that dataset:
#   domains: the synthetic route's reference poses (scikit-image's photographs along a 400 m street, a camera
#            with pose jitter; 300 frames per traversal) rendered by day (the route's RGB database pass itself),
#            at dusk (warm cast, darker), at night (dim blue ambient, street-lamp pools, lit windows, sensor
#            noise) and in snow (washed-out colours, low contrast, white pavement, grey sky, snowflakes). The
#            conditions are frame-aligned: frame i is the same pose in every condition, as Nordland's seasons.
#   train:   one FDN model over the four conditions (every step takes two of them at random) on the `train`
#            traversal; the task evaluates the `test` traversal (the same street driven again, other poses).
#   method:  FDN's place recognition nets at 128 x 128 (images resized, as the reference code does) with base
#            width 16 instead of 64; the place code stays 64 x 8 x 8.
#   losses:  the reference weights (reconstruction 1, appearance 0.003, place 0.01, LSGAN).
#   train:   flip + four-corner perspective, Adam (0.9, 0.999), weight decay 1e-5, no schedule, as the reference;
#            a short run for the budget: batch 8 (the reference's 16), 3 epochs (111 steps, about 2 minutes on one
#            core), the learning rates raised to 2e-4 for the autoencoder and the discriminators (the reference's
#            3e-6 / 1e-5 are for 200 epochs of ~20,000 frames). 2e-4 was chosen over 1e-3 on the train
#            traversal (task.split: train, the 12 pairs of the four-condition model): accuracy within 3 frames
#            51.8 % against 49.7 % on average.
#   task:    the place code flattened and L2-normalised, cosine retrieval, the top-1 correct within 3 frames,
#            PR-AUC with the reference's 11-level smoothing, raw pixels (flattened, cosine) beside it.
# Nothing here was chosen by looking at the test traversal's results (choices were made on the train traversal).
# Run: domadapt fit recipes/place_fdn_embedded_v1.yaml --set train.threads=1
name: place_fdn_embedded_v1
seed: 0
data:
  domains:
    day: {name: synthetic_route, pass_name: database, condition: day, version: v1}
    dusk: {name: synthetic_route, pass_name: database, condition: dusk, version: v1}
    night: {name: synthetic_route, pass_name: database, condition: night, version: v1}
    snow: {name: synthetic_route, pass_name: database, condition: snow, version: v1}
  source: day             # the task's database (reference map)
  target: night           # the task's queries
  image_size: 128
  load_size: 128
  augment: [{name: flip}, {name: perspective, scale: 0.25}]
  channels: 3
method:
  name: fdn
  arch: pr
  base: 16
  place_channels: 64
  appearance_dim: 8
losses:
  reconstruction: {weight: 1.0, kind: l2}
  appearance_compat: {weight: 0.003, mode: lsgan}
  place_domain: {weight: 0.01, mode: lsgan}
train:
  epochs: 3
  decay_epochs: 0
  batch_size: 8
  lr: 2.0e-4
  beta1: 0.9
  beta2: 0.999
  weight_decay: 1.0e-5
  generator: {lr: 2.0e-4}
  discriminator: {lr: 2.0e-4}
  critic_steps: 1
  device: auto
  precision: fp32
  checkpoint_every: 200
  sample_every: 200
  log_every: 25
task:
  name: place_recognition
  descriptor: {name: feature}
  protocols: [raw, adapted]
  directions: [ab]
  frames_aligned: true
  frame_ks: [0, 1, 3, 5]
  pr_frames: 3
  grid_queries: 6
  columns: ["frames±0", "frames±1", "frames±3", "top1@3m", "pr_auc"]

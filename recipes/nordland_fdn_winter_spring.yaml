# FDN on two seasons of the Partitioned Nordland dataset: a two-domain model of winter and spring, evaluated with
# winter as the database and spring as the queries (the pair and order of the reference code's
# config/pr_nordland_winter_spring.yaml, whose evaluation database is winter_images_test and queries
# spring_images_test; that file evaluates the four-season checkpoint on this pair, which is
# recipes/nordland_fdn.yaml with task.pairs [[winter, spring]]). Everything else is recipes/nordland_fdn.yaml:
# the reference settings (128 x 128, flip + four-corner perspective, batch 16, Adam (0.9, 0.999), weight decay 1e-5,
# lr 3e-6 / 1e-5, no schedule, 200 epochs; weights 1 / 0.003 / 0.01, LSGAN), the place code as the descriptor,
# correct within 3 frames. Offline with no files, fit stops with one line saying where the images go.
# Run: domadapt fit recipes/nordland_fdn_winter_spring.yaml
name: nordland_fdn_winter_spring
seed: 0
data:
  domains:
    winter: {name: vpr_folder, layout: frames, root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images,
             pass_name: "winter_images_{split}"}
    spring: {name: vpr_folder, layout: frames, root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images,
             pass_name: "spring_images_{split}"}
  source: winter          # the task's database (reference map)
  target: spring          # the task's queries
  image_size: 128
  load_size: 128
  augment: [{name: flip}, {name: perspective, scale: 0.25}]
  channels: 3
method:
  name: fdn
  arch: pr
  base: 64
  place_channels: 64
  appearance_dim: 8
losses:
  reconstruction: {weight: 1.0, kind: l2}
  appearance_compat: {weight: 0.003, mode: lsgan}
  place_domain: {weight: 0.01, mode: lsgan}
train:
  epochs: 200
  decay_epochs: 0
  batch_size: 16
  lr: 3.0e-6
  beta1: 0.9
  beta2: 0.999
  weight_decay: 1.0e-5
  generator: {lr: 3.0e-6}
  discriminator: {lr: 1.0e-5}
  critic_steps: 1
  device: auto
  precision: fp32
  checkpoint_every: 2000
  sample_every: 2000
  log_every: 100
task:
  name: place_recognition
  descriptor: {name: feature}
  protocols: [adapted]
  directions: [ab]
  frames_aligned: true
  frame_ks: [0, 1, 3, 5, 10]
  pr_frames: 3
  distances: [1.0, 3.0, 10.0]
  grid_queries: 6
  columns: ["frames±0", "frames±1", "frames±3", "frames±5", "frames±10", "pr_auc"]

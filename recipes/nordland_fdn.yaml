# FDN (Tang et al., "Adversarial feature disentanglement for place recognition across changing appearance",
# ICRA 2020; reference code dawnos/fdn-pr, config/pr_nordland_4seasons.yaml): one model over the four seasons of
# the Partitioned Nordland dataset, evaluated as the reference code evaluates it.
#   data:    Partitioned_Nordland_Dataset_lowres/Dataset_images/{train,test}/{season}_images_{train,test}/, four
#            frame-aligned seasons (frame i of every season is the same place; docs/place_data.md). Every
#            training step takes two seasons drawn at random, as the reference's PRDataset.collate does.
#   train:   128 x 128 (images resized, as the reference's transforms), horizontal flip + the four-corner
#            perspective warp (its RandomFourPointCrop), batch 16, Adam (0.9, 0.999), weight decay 1e-5,
#            lr 3e-6 for the autoencoder and 1e-5 for both discriminators, no schedule, 200 epochs.
#   losses:  pixel L2 reconstruction (weight 1), appearance compatibility 0.003, place domain 0.01, LSGAN.
#   task:    the place code (64 x 8 x 8) flattened and L2-normalised (`feature`), cosine retrieval, the top-1
#            match correct within 3 frames (the reference's place_threshold), PR-AUC with its 11-level
#            smoothing; the reference's evaluation pair: spring as the database, winter as the queries.
#            task.pairs (null here) evaluates more pairs of the same model: recipes/studies/fdn_table5.yaml.
# Offline with no files, fit stops with one line saying where the images go.
# Run: domadapt fit recipes/nordland_fdn.yaml
name: nordland_fdn
seed: 0
data:
  domains:
    spring: {name: vpr_folder, layout: frames, root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images,
             pass_name: "spring_images_{split}"}
    summer: {name: vpr_folder, layout: frames, root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images,
             pass_name: "summer_images_{split}"}
    fall: {name: vpr_folder, layout: frames, root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images,
           pass_name: "fall_images_{split}"}
    winter: {name: vpr_folder, layout: frames, root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images,
             pass_name: "winter_images_{split}"}
  source: spring          # the task's database (reference map)
  target: winter          # the task's queries
  image_size: 128
  load_size: 128          # every image resized to 128 x 128, then augmented at that size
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
  distances: [1.0, 3.0, 10.0]   # positions are frame numbers (frame_spacing 1): metres here count frames
  grid_queries: 6
  columns: ["frames±0", "frames±1", "frames±3", "frames±5", "frames±10", "pr_auc"]

# The embedded place recognition run on version v1 of the synthetic route (the photo facade): the recipe
# docs/results.md's v1 tables were measured with, kept as it was (recipes/place_embedded.yaml is the v2 default).
# This is a stand-in for the MDI paper's KAIST protocol (recipes/place_kaist.yaml), not that protocol:
#   source (A): the RGB reference pass of the synthetic route (scikit-image's photographs laid along a 400 m
#               street, a camera with pose jitter; 300 frames per traversal);
#   target (B): the thermal-like query pass of the same route at another time (grey levels remapped
#               non-monotonically, lower resolution, blur, sensor noise, hot objects; 16-bit PNG; 400 frames).
# The invariance learner trains on the `train` traversal (no positions used); the task evaluates the `test`
# traversal: every thermal query retrieves reference images, the position of the match is checked in metres.
# The method and losses are the paper's (Eq. 6, lambdas 1 / 0.1 / 0.1, cycle 10, LSGAN, pool 50) with reduced nets
# and a short schedule. Nothing here was chosen by looking at the query pass's results.
name: place_embedded_v1
seed: 0
data:
  source: {name: synthetic_route, pass_name: database, version: v1}
  target: {name: synthetic_route, pass_name: queries, version: v1}
  image_size: [48, 64]
  load_size: [54, 72]
  flip: false            # a mirrored street is another street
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
  epochs: 6
  decay_epochs: 3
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
  name: place_recognition
  descriptor: {name: densevlad, k: 64}
  protocols: [raw, adapted]
  directions: [ab, ba]
  encode_size: [48, 64]

# The embedded place recognition default: version v2 of the synthetic multispectral route (the street,
# calibrated on the raw baselines and frozen: docs/place_data.md), offline, sized for a 2-core CPU.
# This is a stand-in for the MDI paper's KAIST protocol (recipes/place_kaist.yaml), not that protocol:
#   source (A): the RGB reference pass, driven by day in the lane by the facade (terraces of repeated house
#               designs, trees, lamp posts, parked cars; 8-bit PNG);
#   target (B): the thermal query pass after sunset, another drive (lane changes, camera higher and turned, its
#               own speed), rendered from materials and temperatures through a thermal sensor model (16-bit PNG).
# The invariance learner trains on the `train` traversal (no positions used); the task evaluates the `test`
# traversal: every thermal query retrieves reference images, the position of the match is checked in metres.
# The method and losses are the paper's (Eq. 6, lambdas 1 / 0.1 / 0.1, cycle 10, LSGAN, pool 50) with reduced nets.
# The schedule: the last 10 % of each domain's train traversal is held out, the learner validates on it after
# every epoch (the weighted cycle, domain and SSIM terms: docs/recipes.md) and stops once that has not improved for
# 3 validations, within 10 epochs (about 15 min per run on the 2-core AMD EPYC with AVX2, so that Table I's 18 runs
# fit about 2 hours there). The README's command runs a reduced schedule of 4 epochs.
# The paper's own schedule is the studies' `reference_schedule` variant (for a GPU).
# Nothing here was chosen by looking at the query pass's results.
name: place_embedded
seed: 0
data:
  source: {name: synthetic_route, pass_name: database, version: v2}
  target: {name: synthetic_route, pass_name: queries, version: v2}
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
  epochs: 10
  decay_epochs: 5
  batch_size: 4
  lr: 2.0e-4
  beta1: 0.5
  device: auto
  precision: auto
  channels_last: true
  val_fraction: 0.1
  validate_every: 1
  patience: 3
  checkpoint_every: 200
  sample_every: 200
  log_every: 25
task:
  name: place_recognition
  descriptor: {name: densevlad, k: 64}
  protocols: [raw, adapted]
  directions: [ab, ba]
  encode_size: [48, 64]

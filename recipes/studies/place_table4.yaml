# The MDI paper's Table IV (the ablation of the constraints) on the embedded synthetic route, version v2 (the
# street, calibrated on the raw baselines; a stand-in, not KAIST): cycle only; + domain consistency (Eq. 3);
# + diversity (the triplet, Eq. 5); + SSIM discriminability (Eq. 4) = the full objective (Eq. 6). MDI invariant
# images with DenseVLAD, both directions. Each learner trains until its held-out criterion stops improving, within
# the base recipe's 10 epochs (recipes/place_embedded.yaml); the criterion is the weighted sum of the variant's own
# non-adversarial terms, so it is compared within a variant, not across. The `full` variant's recipe is Table I's
# `mdi` (recipes/studies/place_table1.yaml): its run directories can be copied over. `reference_schedule` (not run
# by default) is the full model with the paper's nets and schedule, for a GPU.
# Run: domadapt study recipes/studies/place_table4.yaml       (v1's table: place_table4_v1.yaml)
name: place_table4
recipe: ../place_embedded.yaml
title: "Table IV (embedded synthetic route v2): MDI ablation, top-N accuracy within d metres, %"
seeds: [0, 1, 2]
set: {task.protocols: [adapted]}
variants:
  cycle:
    label: "cycle only"
    set: {losses: {adversarial: {weight: 1.0, mode: lsgan, pool_size: 50}, cycle: {weight: 10.0}}}
  cycle_domain:
    label: "+ domain consistency"
    set: {losses: {adversarial: {weight: 1.0, mode: lsgan, pool_size: 50}, cycle: {weight: 10.0},
                   domain: {weight: 1.0}}}
  cycle_domain_div:
    label: "+ diversity"
    set: {losses: {adversarial: {weight: 1.0, mode: lsgan, pool_size: 50}, cycle: {weight: 10.0},
                   domain: {weight: 1.0}, triplet_divs: {weight: 0.1, margin: 1.0}}}
  full:
    label: "+ discriminability (full MDI)"
  reference_schedule:
    # The paper's settings (recipes/place_kaist.yaml) on the embedded route: about 250,000 steps, for a GPU.
    label: "full MDI, the paper's schedule"
    default: false
    set:
      data.image_size: 128
      data.load_size: 143
      data.interpolation: bicubic
      method: {name: mdi, ngf: 64, nef: 64, ndf: 64, n_blocks: 9, invariant_blocks: 9, n_layers_d: 3}
      train: {epochs: 200, decay_epochs: 100, batch_size: 1, lr: 2.0e-4, beta1: 0.5, device: auto, precision: auto,
              channels_last: true, checkpoint_every: 2000, sample_every: 2000, log_every: 100}
      task.encode_size: 128
table:
  protocols: [adapted_ab, adapted_ba]
  metrics: [top1@1m, top1@3m, top1@5m, top1@10m, top5@5m, top5@10m, R@1]
  protocol_titles:
    adapted_ab: "RGB ref / thermal query"
    adapted_ba: "thermal ref / RGB query"

# The MDI paper's Table II on version v1 of the embedded synthetic driving scenes, kept as measured in
# docs/results.md (recipes/studies/segmentation_table2.yaml is the v4 table). A stand-in, not the MFNet dataset:
# semantic segmentation of thermal-like images by heads trained on labelled RGB, for MFNet and the narrow SegNet.
# Rows: source only and target only (no invariance learner: the passthrough method), CycleGAN (heads trained on RGB
# translated into thermal, scored on raw thermal), MDI (heads trained and scored on invariant images).
# Every setting was fixed before the test scenes were scored.
# Run: domadapt study recipes/studies/segmentation_table2_v1.yaml
name: segmentation_table2_v1
recipe: ../segmentation_embedded_v1.yaml
title: "Table II (embedded synthetic driving scenes v1): per-class accuracy, class average, mIoU, %"
seeds: [0, 1, 2]
set: {task.net: [mfnet, segnet], task.fast_inference: false}  # scored under autocast, as measured
variants:
  baselines:
    label: "Source / target only"
    set: {method: {name: passthrough}, losses: {}, task.protocols: [source_only, target_only]}
  cyclegan:
    label: "CycleGAN"
    set:
      method: {name: cyclegan, ngf: 32, ndf: 32, n_blocks: 6, n_layers_d: 3}
      losses: {adversarial: {weight: 1.0, mode: lsgan, pool_size: 50}, cycle: {weight: 10.0}}
      task.protocols: [adapted]
  mdi:
    label: "MDI"
    set: {task.protocols: [adapted]}
  reference_schedule:
    # The paper's settings (recipes/mfnet_segmentation.yaml) on the embedded scenes, for a GPU.
    label: "MDI, the paper's schedule"
    default: false
    set:
      method: {name: mdi, ngf: 64, nef: 64, ndf: 64, n_blocks: 9, invariant_blocks: 9, n_layers_d: 3}
      train: {epochs: 200, decay_epochs: 100, batch_size: 1, lr: 2.0e-4, beta1: 0.5, device: auto, precision: auto,
              channels_last: true, checkpoint_every: 2000, sample_every: 2000, log_every: 100}
      task.protocols: [adapted]
      task.epochs: 100
      task.val_fraction: 0.0
      task.patience: 0
table:
  protocols: [mfnet:source_only, mfnet:adapted, mfnet:target_only, segnet:source_only, segnet:adapted,
              segnet:target_only, mfnet:source_only.night, mfnet:adapted.night, mfnet:target_only.night,
              segnet:source_only.night, segnet:adapted.night, segnet:target_only.night]
  metrics: [unlab, car, person, bike, curve, stop, guard, cone, bump, avg, mIoU]
  protocol_titles:
    mfnet:source_only: "MFNet, source only"
    mfnet:adapted: "MFNet, adapted"
    mfnet:target_only: "MFNet, target only"
    segnet:source_only: "SegNet, source only"
    segnet:adapted: "SegNet, adapted"
    segnet:target_only: "SegNet, target only"
    mfnet:source_only.night: "MFNet, source only, night"
    mfnet:adapted.night: "MFNet, adapted, night"
    mfnet:target_only.night: "MFNet, target only, night"
    segnet:source_only.night: "SegNet, source only, night"
    segnet:adapted.night: "SegNet, adapted, night"
    segnet:target_only.night: "SegNet, target only, night"

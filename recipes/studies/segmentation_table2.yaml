# The MDI paper's Table II on the embedded synthetic driving scenes (a stand-in, not the MFNet dataset): semantic
# segmentation of thermal-like images by heads trained on labelled RGB, for MFNet and the narrow SegNet.
# Rows: source only and target only (no invariance learner: the identity method), CycleGAN (heads trained on RGB
# translated into thermal, scored on raw thermal), MDI (heads trained and scored on invariant images).
# Sized for a 2-core CPU; every setting was fixed before the test scenes were scored.
# Run: domadapt study recipes/studies/segmentation_table2.yaml
name: segmentation_table2
recipe: ../segmentation_embedded.yaml
title: "Table II (embedded synthetic driving scenes): per-class accuracy, class average, mIoU, %"
seeds: [0, 1, 2]
set: {task.net: [mfnet, segnet], task.fast_inference: false}  # scored under autocast, as measured
variants:
  baselines:
    label: "Source / target only"
    set: {method: {name: identity}, losses: {}, task.protocols: [source_only, target_only]}
  cyclegan:
    label: "CycleGAN"
    set:
      method: {name: cyclegan, ngf: 32, ndf: 32, n_blocks: 6, n_layers_d: 3}
      losses: {adversarial: {weight: 1.0, mode: lsgan, pool_size: 50}, cycle: {weight: 10.0}}
      task.protocols: [adapted]
  mdi:
    label: "MDI"
    set: {task.protocols: [adapted]}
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

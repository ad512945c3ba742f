# The calibration of the embedded route's version v2 (the street, docs/place_data.md): the two raw baselines of
# the MDI paper's Table I, with no learner, scored on the calibration traversal (the route's `train` split: its
# own reference and query drives, never the test queries). The route's difficulty was chosen so that these land
# in the paper's KAIST band (RGB map / thermal queries, top-1 within 10 m between 8 and 20 %, within 3 m under
# 15 %) and then frozen: the v2 defaults of the synthetic_route source are the chosen parameters. The spread is
# over worlds: `*_world1` and `*_world2` are the calibration traversals of the routes of data seeds 1 and 2.
# Run: domadapt study recipes/studies/place_calibration.yaml
name: place_calibration
recipe: ../place_embedded.yaml
title: "Calibration of the synthetic route v2 on the raw baselines (calibration traversal, no learner), %"
seeds: [0]
set:
  data.source: {name: synthetic_route, pass_name: database, version: v2}
  data.target: {name: synthetic_route, pass_name: queries, version: v2}
  method: {name: passthrough}
  losses: {}
  task.protocols: [raw]
  task.split: train
variants:
  densevlad:
    label: "DenseVLAD (raw), world 0"
  densevlad_world1:
    label: "DenseVLAD (raw), world 1"
    set: {data.source.seed: 1, data.target.seed: 1}
  densevlad_world2:
    label: "DenseVLAD (raw), world 2"
    set: {data.source.seed: 2, data.target.seed: 2}
  bow:
    label: "DSIFT + BoW (raw), world 0"
    set: {task.descriptor: {name: bow, k: 64}}
  bow_world1:
    label: "DSIFT + BoW (raw), world 1"
    set: {task.descriptor: {name: bow, k: 64}, data.source.seed: 1, data.target.seed: 1}
  bow_world2:
    label: "DSIFT + BoW (raw), world 2"
    set: {task.descriptor: {name: bow, k: 64}, data.source.seed: 2, data.target.seed: 2}
table:
  protocols: [raw_ab, raw_ba]
  metrics: [top1@1m, top1@3m, top1@5m, top1@10m, top5@10m, R@1]
  protocol_titles:
    raw_ab: "RGB ref / thermal query"
    raw_ba: "thermal ref / RGB query"

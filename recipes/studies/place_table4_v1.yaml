# The MDI paper's Table IV (the ablation of the constraints) on version v1 of the embedded synthetic route (the
# photo facade), kept as measured in docs/results.md (recipes/studies/place_table4.yaml is the v2 table). A
# stand-in, not KAIST: cycle only; + domain consistency (Eq. 3); + diversity (the triplet, Eq. 5); + SSIM
# discriminability (Eq. 4) = the full objective (Eq. 6). MDI invariant images with DenseVLAD, both directions.
# Run: domadapt study recipes/studies/place_table4_v1.yaml
name: place_table4_v1
recipe: ../place_embedded_v1.yaml
title: "Table IV (embedded synthetic route v1): MDI ablation, top-N accuracy within d metres, %"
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
table:
  protocols: [adapted_ab, adapted_ba]
  metrics: [top1@1m, top1@3m, top1@5m, top1@10m, top5@5m, top5@10m, R@1]
  protocol_titles:
    adapted_ab: "RGB ref / thermal query"
    adapted_ba: "thermal ref / RGB query"

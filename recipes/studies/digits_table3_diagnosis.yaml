# Diagnosis of two of Table III's shortfalls on the embedded digits (recipes/studies/digits_table3.yaml): DANN and
# DRCN end below source only there. Each variant changes one setting of its method's row, to see which part of
# the method moves the target accuracy; none of them replaces the table's row, which keeps the paper's and the
# official code's settings. Read them as a diagnosis: they were run after the table's figures were seen.
#   source_only: the table's source only row, rerun here (its head's checkpoint is what the BatchNorm diagnosis of
#                benchmarks/digits_diagnosis.py compares with).
#   dann:        the table's row, rerun here so that every variant runs on one CPU and precision.
#   dann_paper:  DANN with the paper's optimiser (SGD, lr 0.01, momentum 0.9, annealed) for the head and the domain
#                classifier, in place of the task's Adam 1e-3.
#   drcn:        the table's row, rerun here.
#   drcn_clean:  DRCN reconstructing clean target images (denoise 0): no corrupted target batch passes the encoder's
#                BatchNorm in train mode, so its running statistics average source and clean target batches.
#   drcn_sum:    DRCN minimising lam L_c + (1 - lam) L_r every step (alternate: false), so that the label pathway
#                has all of the head's steps rather than every other one.
# Run: domadapt study recipes/studies/digits_table3_diagnosis.yaml --jobs 2
name: digits_table3_diagnosis
recipe: ../digits_embedded.yaml
title: "Table III diagnosis (embedded digits: MNIST -> optdigits): target test accuracy, %"
seeds: [0, 1, 2]
set: {task.repeats: 1, method: {name: passthrough}, losses: {}, task.protocols: [head_adaptation]}
variants:
  source_only:
    label: "Source only"
    set: {task.protocols: [source_only]}
  dann:
    label: "DANN, the table's settings"
    set: {task.adaptation: [{name: dann}]}
  dann_paper:
    label: "DANN, the paper's SGD"
    set: {task.adaptation: [{name: dann, optimizer: paper}]}
  drcn:
    label: "DRCN, the table's settings"
    set: {task.adaptation: [{name: drcn}]}
  drcn_clean:
    label: "DRCN, clean reconstruction input"
    set: {task.adaptation: [{name: drcn, denoise: 0.0}]}
  drcn_sum:
    label: "DRCN, weighted sum every step"
    set: {task.adaptation: [{name: drcn, alternate: false}]}
table:
  protocols: [source_only, dann, drcn]
  metrics: [accuracy]

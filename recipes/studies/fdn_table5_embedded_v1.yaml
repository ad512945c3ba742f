# FDN's two-domain against four-domain comparison (recipes/studies/fdn_table5.yaml) embedded on version v1 of the
# synthetic route (the photo facade), kept as docs/results.md's v1 table was measured: four appearance conditions (day, dusk, night, snow; frame-aligned renderings of the same reference poses,
# a stand-in for Nordland's seasons, not that dataset), sized for a 2-core CPU (recipes/place_fdn_embedded_v1.yaml:
# FDN at 128 x 128 with base width 16, a few minutes per run).
# Pairs: the 12 ordered (database, query) pairs of the four conditions. One two-domain model per unordered pair
# (6 models; FDN's losses treat the two domains alike), each evaluated with either condition as the database; the
# one four-condition model evaluated on all 12 pairs in the same run (task.pairs), with raw pixels (flattened,
# cosine) beside it. Every setting was fixed before the test traversal was scored.
# Side by side: python -m domadapt_place.side_by_side runs/fdn_table5_embedded_v1/study.json (plugins/place/README.md)
# 21 runs of about 2.5 minutes each on one core (train.threads=1 below).
# Run: domadapt study recipes/studies/fdn_table5_embedded_v1.yaml
name: fdn_table5_embedded_v1
recipe: ../place_fdn_embedded_v1.yaml
set: [train.threads=1]
title: "FDN on the synthetic route's conditions: two-condition models against one four-condition model (PR-AUC and accuracy within 3 frames, %)"
seeds: [0, 1, 2]
variants:
  day_dusk:
    label: "2 conditions: day + dusk"
    set:
      data.domains: {day: &day {name: synthetic_route, pass_name: database, condition: day, version: v1}, dusk: &dusk {name: synthetic_route, pass_name: database, condition: dusk, version: v1}}
      data.source: day
      data.target: dusk
      task.protocols: [adapted]
      task.pairs: [[day, dusk], [dusk, day]]
  day_night:
    label: "2 conditions: day + night"
    set:
      data.domains: {day: *day, night: &night {name: synthetic_route, pass_name: database, condition: night, version: v1}}
      data.source: day
      data.target: night
      task.protocols: [adapted]
      task.pairs: [[day, night], [night, day]]
  day_snow:
    label: "2 conditions: day + snow"
    set:
      data.domains: {day: *day, snow: &snow {name: synthetic_route, pass_name: database, condition: snow, version: v1}}
      data.source: day
      data.target: snow
      task.protocols: [adapted]
      task.pairs: [[day, snow], [snow, day]]
  dusk_night:
    label: "2 conditions: dusk + night"
    set:
      data.domains: {dusk: *dusk, night: *night}
      data.source: dusk
      data.target: night
      task.protocols: [adapted]
      task.pairs: [[dusk, night], [night, dusk]]
  dusk_snow:
    label: "2 conditions: dusk + snow"
    set:
      data.domains: {dusk: *dusk, snow: *snow}
      data.source: dusk
      data.target: snow
      task.protocols: [adapted]
      task.pairs: [[dusk, snow], [snow, dusk]]
  night_snow:
    label: "2 conditions: night + snow"
    set:
      data.domains: {night: *night, snow: *snow}
      data.source: night
      data.target: snow
      task.protocols: [adapted]
      task.pairs: [[night, snow], [snow, night]]
  four_conditions:
    label: "4 conditions, one model"
    set:
      task.pairs: [[day, dusk], [dusk, day], [day, night], [night, day], [day, snow], [snow, day], [dusk, night], [night, dusk], [dusk, snow], [snow, dusk], [night, snow], [snow, night]]
table:
  protocols: [raw_day_dusk, raw_dusk_day, raw_day_night, raw_night_day, raw_day_snow, raw_snow_day, raw_dusk_night, raw_night_dusk, raw_dusk_snow, raw_snow_dusk, raw_night_snow, raw_snow_night,
              adapted_day_dusk, adapted_dusk_day, adapted_day_night, adapted_night_day, adapted_day_snow, adapted_snow_day, adapted_dusk_night, adapted_night_dusk, adapted_dusk_snow, adapted_snow_dusk, adapted_night_snow, adapted_snow_night]
  metrics: [pr_auc, "frames±3", "frames±0"]
  protocol_titles:
    raw_day_dusk: "raw pixels, day database / dusk queries"
    raw_dusk_day: "raw pixels, dusk database / day queries"
    raw_day_night: "raw pixels, day database / night queries"
    raw_night_day: "raw pixels, night database / day queries"
    raw_day_snow: "raw pixels, day database / snow queries"
    raw_snow_day: "raw pixels, snow database / day queries"
    raw_dusk_night: "raw pixels, dusk database / night queries"
    raw_night_dusk: "raw pixels, night database / dusk queries"
    raw_dusk_snow: "raw pixels, dusk database / snow queries"
    raw_snow_dusk: "raw pixels, snow database / dusk queries"
    raw_night_snow: "raw pixels, night database / snow queries"
    raw_snow_night: "raw pixels, snow database / night queries"
    adapted_day_dusk: "day database / dusk queries"
    adapted_dusk_day: "dusk database / day queries"
    adapted_day_night: "day database / night queries"
    adapted_night_day: "night database / day queries"
    adapted_day_snow: "day database / snow queries"
    adapted_snow_day: "snow database / day queries"
    adapted_dusk_night: "dusk database / night queries"
    adapted_night_dusk: "night database / dusk queries"
    adapted_dusk_snow: "dusk database / snow queries"
    adapted_snow_dusk: "snow database / dusk queries"
    adapted_night_snow: "night database / snow queries"
    adapted_snow_night: "snow database / night queries"

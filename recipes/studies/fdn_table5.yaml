# The FDN paper's two-domain against four-domain comparison on Partitioned Nordland (Tang et al., ICRA 2020; the
# reference code's config/pr_nordland_X_Y.yaml for the two-season models and config/pr_nordland_4seasons.yaml for
# the one model of all seasons, evaluated on a season pair by config/pr_nordland_winter_spring.yaml).
# Pairs: the 12 ordered (database, query) pairs of the four seasons. A two-domain model trains on the images of
# its two seasons with no order between them (its losses treat the two domains alike), so one model per unordered
# pair, 6 models, serves both orders of its pair: each is evaluated with either season as the database
# (task.pairs [[X, Y], [Y, X]]). The one four-season model (recipes/nordland_fdn.yaml) is trained once and
# evaluated on all 12 pairs in the same run (task.pairs). Every run uses the reference settings (200 epochs).
# Rows: adapted_<database>_<query>; python -m domadapt_place.side_by_side prints the pairs side by side
# (plugins/place/README.md). Needs the Partitioned Nordland images (docs/place_data.md).
# Run: domadapt study recipes/studies/fdn_table5.yaml
name: fdn_table5
recipe: ../nordland_fdn.yaml
title: "FDN on Partitioned Nordland: two-season models against one four-season model (PR-AUC and accuracy within 3 frames, %)"
seeds: [0]
variants:
  spring_summer:
    label: "2 seasons: spring + summer"
    set:
      data.domains:
        spring: &spring {name: vpr_folder, layout: frames,
                  root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images, pass_name: "spring_images_{split}"}
        summer: &summer {name: vpr_folder, layout: frames,
                  root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images, pass_name: "summer_images_{split}"}
      data.source: spring
      data.target: summer
      task.pairs: [[spring, summer], [summer, spring]]
  spring_fall:
    label: "2 seasons: spring + fall"
    set:
      data.domains:
        spring: *spring
        fall: &fall {name: vpr_folder, layout: frames,
                  root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images, pass_name: "fall_images_{split}"}
      data.source: spring
      data.target: fall
      task.pairs: [[spring, fall], [fall, spring]]
  spring_winter:
    label: "2 seasons: spring + winter"
    set:
      data.domains:
        spring: *spring
        winter: &winter {name: vpr_folder, layout: frames,
                  root: ~/datasets/Partitioned_Nordland_Dataset_lowres/Dataset_images, pass_name: "winter_images_{split}"}
      data.source: spring
      data.target: winter
      task.pairs: [[spring, winter], [winter, spring]]
  summer_fall:
    label: "2 seasons: summer + fall"
    set:
      data.domains:
        summer: *summer
        fall: *fall
      data.source: summer
      data.target: fall
      task.pairs: [[summer, fall], [fall, summer]]
  summer_winter:
    label: "2 seasons: summer + winter"
    set:
      data.domains:
        summer: *summer
        winter: *winter
      data.source: summer
      data.target: winter
      task.pairs: [[summer, winter], [winter, summer]]
  fall_winter:
    label: "2 seasons: fall + winter"
    set:
      data.domains:
        fall: *fall
        winter: *winter
      data.source: fall
      data.target: winter
      task.pairs: [[fall, winter], [winter, fall]]
  four_seasons:
    label: "4 seasons, one model"
    set:
      task.pairs: [[spring, summer], [summer, spring], [spring, fall], [fall, spring], [spring, winter], [winter, spring], [summer, fall], [fall, summer], [summer, winter], [winter, summer], [fall, winter], [winter, fall]]
table:
  protocols: [adapted_spring_summer, adapted_summer_spring, adapted_spring_fall, adapted_fall_spring, adapted_spring_winter, adapted_winter_spring, adapted_summer_fall, adapted_fall_summer, adapted_summer_winter, adapted_winter_summer, adapted_fall_winter, adapted_winter_fall]
  metrics: [pr_auc, "frames±3", "frames±0"]
  protocol_titles:
    adapted_spring_summer: "spring database / summer queries"
    adapted_summer_spring: "summer database / spring queries"
    adapted_spring_fall: "spring database / fall queries"
    adapted_fall_spring: "fall database / spring queries"
    adapted_spring_winter: "spring database / winter queries"
    adapted_winter_spring: "winter database / spring queries"
    adapted_summer_fall: "summer database / fall queries"
    adapted_fall_summer: "fall database / summer queries"
    adapted_summer_winter: "summer database / winter queries"
    adapted_winter_summer: "winter database / summer queries"
    adapted_fall_winter: "fall database / winter queries"
    adapted_winter_fall: "winter database / fall queries"

# FDN's linear-Gaussian toy (synthetic; plugins/disentangle) as a table: the recipe's two domains (d1's appearance
# spread three times d0's), two domains differing in one appearance mean only, and six (d0-d5, whose appearance
# means differ in every direction), the last two also without the adversarial losses.
# Rows: place / appearance code; columns: canonical correlation (test split, %) with the place latent s, the
# appearance latent a, a's mean-varying part and a's mean-invariant part (empty from six domains on).
# Run: domadapt study recipes/studies/fdn_toys.yaml   (15 runs, about 30 min on one core each of a 2-core CPU)
# Measured (seeds 0, 1, 2), place code cc with s / with a: 2 domains 99.2 ± 0.4 / 10.0 ± 2.6; 2 domains, one mean
# only 71.7 ± 4.2 / 53.4 ± 7.9; the same, autoencoder only 61.8 ± 1.2 / 62.5 ± 3.4; 6 domains 99.5 ± 0.5 /
# 7.1 ± 3.6; 6 domains, autoencoder only 60.8 ± 5.9 / 63.3 ± 9.7 (full table: plugins/disentangle/README.md).
name: fdn_toys
recipe: ../fdn_toy_gaussian.yaml
title: "FDN linear-Gaussian toy: canonical correlation (test split, %) of each code with each latent"
set: [train.threads=1]
seeds: [0, 1, 2]
variants:
  two_domains:
    label: "2 domains (d0, d1; d1's appearance spread 3x)"
  two_domains_mean_only:
    label: "2 domains differing in one appearance mean"
    set: {data.domains.d1.appearance_std: 0.1}
  two_domains_no_adversary:
    label: "2 domains differing in one appearance mean, autoencoder only"
    set: {data.domains.d1.appearance_std: 0.1, losses.appearance_compat.weight: 0, losses.place_domain.weight: 0}
  six_domains:
    label: "6 domains (d0-d5)"
    set:
      data.domains.d1.appearance_std: 0.1
      data.domains.d2: {name: linear_gaussian, domain: 2}
      data.domains.d3: {name: linear_gaussian, domain: 3}
      data.domains.d4: {name: linear_gaussian, domain: 4}
      data.domains.d5: {name: linear_gaussian, domain: 5}
  six_domains_no_adversary:
    label: "6 domains, autoencoder only"
    set:
      data.domains.d1.appearance_std: 0.1
      data.domains.d2: {name: linear_gaussian, domain: 2}
      data.domains.d3: {name: linear_gaussian, domain: 3}
      data.domains.d4: {name: linear_gaussian, domain: 4}
      data.domains.d5: {name: linear_gaussian, domain: 5}
      losses.appearance_compat.weight: 0
      losses.place_domain.weight: 0
table:
  protocols: [place_code, appearance_code]
  metrics: [cc_place_latent, cc_appearance_latent, cc_varying_appearance, cc_invariant_appearance]
  protocol_titles: {place_code: "place code", appearance_code: "appearance code"}

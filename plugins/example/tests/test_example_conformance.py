"""The package's plugins pass domadapt's conformance kit, run as any plugin package would run it: through the
``domadapt_kit`` fixture of domadapt's pytest plugin."""


def test_folder_pair_csv_conforms(domadapt_kit):
    result = domadapt_kit.check_dataset("folder_pair_csv")
    assert any("unknown split" in line for line in result.checked)


def test_edge_consistency_conforms(domadapt_kit):
    result = domadapt_kit.check_loss("edge_consistency")
    assert any("interrupted and resumed" in line for line in result.checked)

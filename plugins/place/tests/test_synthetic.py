"""The synthetic multispectral route, version v1 (the photo facade of the tables measured before v2): determinism,
its VPR names, its thermal pass, and that it holds places. Version v2 (the street) is tests/test_street.py's."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image

_PLUGIN = Path(__file__).resolve().parents[1]
for _p in (_PLUGIN, _PLUGIN.parents[1]):  # the plugin, then the repository root (the core)
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from domadapt.config import build  # noqa: E402
from domadapt.data.imageio import DepthNorm  # noqa: E402
from domadapt.errors import DataError, RecipeError  # noqa: E402
from domadapt_place import synthetic  # noqa: E402
from domadapt_place.data import CSVPosesDataset, VPRFolderDataset, parse_vpr_name  # noqa: E402
from domadapt_place.synthetic import THERMAL_COUNTS, RouteWorld, SyntheticRouteDataset  # noqa: E402

TINY = {"route_length": 60.0, "ref_spacing": 3.0, "query_spacing": 2.5, "image_size": [32, 48], "version": "v1"}


def config(**options):
    return build(SyntheticRouteDataset.Config, {**TINY, **options})


@pytest.fixture(scope="module")
def route(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("route") / "r"
    synthetic.ensure_route(config(root=str(root)))
    return root


def files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def poses(folder: Path) -> dict[str, np.ndarray]:
    with open(folder / "poses.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "filename"}
    out["filename"] = [r["filename"] for r in rows]
    return out


def test_layout_counts_and_readme(route):
    assert sorted(p.relative_to(route).as_posix() for p in route.glob("*/*")) == [
        "test/database", "test/queries", "train/database", "train/queries"]
    counts = {f"{s}/{p}": len(list((route / s / p).glob("*.png"))) for s in ("train", "test")
              for p in ("database", "queries")}
    assert counts == {"train/database": 20, "train/queries": 24, "test/database": 20, "test/queries": 24}
    readme = (route / "README.txt").read_text()
    assert readme.startswith("Synthetic multispectral route (a stand-in made from scikit-image's photographs, "
                             "not KAIST).")
    assert "NOT real sensor data" in readme and "16-bit PNG counts 7000-9500" in readme
    assert json.loads((route / "params.json").read_text())["seed"] == 0


def test_generation_is_deterministic_by_seed(route, tmp_path):
    synthetic.generate_route(config(), tmp_path / "again")
    assert files(tmp_path / "again") == files(route)
    synthetic.generate_route(config(seed=1), tmp_path / "other")
    other = files(tmp_path / "other")
    same = [k for k in other if k.endswith(".png") and other[k] == files(route).get(k)]
    assert not same


def test_names_parse_back_to_the_positions_written(route):
    world = RouteWorld(0, TINY["route_length"], tuple(TINY["image_size"]))
    for split in ("train", "test"):
        for pass_name in ("database", "queries"):
            ds = SyntheticRouteDataset(config(root=str(route), pass_name=pass_name)).load(split)
            p = poses(route / split / pass_name)
            assert ds.names == p["filename"]
            np.testing.assert_array_equal(ds.positions, np.stack([p["x"], p["y"]], 1))
            assert [parse_vpr_name(n) for n in ds.names] == [(x, y) for x, y in zip(p["x"], p["y"])]
            # The position written is the camera's: the route point at arc length s, moved by the offset.
            east, north = world.position(p["s_m"], p["lateral_m"])
            np.testing.assert_allclose(ds.positions, np.stack([east, north], 1), atol=0.005 + 1e-5)  # names hold 1 cm
            assert ds.frames.tolist() == list(range(len(ds)))
            assert ds.target(3) == {"position": [p["x"][3], p["y"][3]], "frame": 3, "name": p["filename"][3]}
    # The same files through the plain VPR loader and the CSV loader (poses.csv has filename,x,y,frame).
    vpr = VPRFolderDataset(build(VPRFolderDataset.Config, {"root": str(route), "pass_name": "queries"})).load("test")
    via_csv = CSVPosesDataset(build(CSVPosesDataset.Config, {"root": str(route / "test" / "queries"),
                                                           "test_csv": "poses.csv"})).load("test")
    np.testing.assert_array_equal(vpr.positions, via_csv.positions)
    # The route spans its length: first and last reference within a spacing of its ends.
    ref = poses(route / "test" / "database")
    assert ref["s_m"].min() < 3.0 + 0.75 and ref["s_m"].max() > 60.0 - 3.0 - 0.75


def test_query_poses_never_equal_reference_poses(route):
    for split in ("train", "test"):
        ref, q = poses(route / split / "database"), poses(route / split / "queries")
        dist = np.hypot(q["x"][:, None] - ref["x"][None], q["y"][:, None] - ref["y"][None])
        assert dist.min() >= 0.01
        assert np.abs(q["s_m"][:, None] - ref["s_m"][None]).min() >= 0.05
    # The two splits are different traversals of the same route.
    a, b = poses(route / "train" / "database"), poses(route / "test" / "database")
    assert not np.allclose(a["s_m"], b["s_m"])
    assert np.abs(a["lateral_m"]).max() <= 0.6 and np.abs(a["yaw_deg"]).max() <= 8.0


def test_thermal_pass_is_16bit_in_the_stated_range(route):
    query_files = sorted((route / "test" / "queries").glob("*.png"))
    raw = np.stack([np.asarray(Image.open(p)) for p in query_files])
    assert raw.dtype == np.uint16
    assert raw.min() >= THERMAL_COUNTS[0] and raw.max() <= THERMAL_COUNTS[1]
    assert raw.max() - raw.min() > 1000  # the range is used, not one flat level
    ds = SyntheticRouteDataset(config(root=str(route), pass_name="queries")).load("test")
    assert (ds.header.channels, ds.header.bits, ds.header.height, ds.header.width) == (1, 16, 32, 48)
    assert ds.depth == DepthNorm(rule="fixed", low=7000.0, high=9500.0)
    image, _ = ds[0]
    expected = (raw[0].astype(np.float32) - 7000) / 2500
    np.testing.assert_allclose(image[0].numpy(), expected, atol=1e-6)
    ref = SyntheticRouteDataset(config(root=str(route))).load("test")
    assert (ref.header.channels, ref.header.bits) == (3, 8)
    assert "not KAIST" in ref.description and "stand-in" in SyntheticRouteDataset.description


def _luminance(rgb: torch.Tensor) -> torch.Tensor:
    return 0.299 * rgb[:, 0] + 0.587 * rgb[:, 1] + 0.114 * rgb[:, 2]


def test_thermal_is_a_non_monotonic_function_of_the_scene(route):
    world = RouteWorld(0, TINY["route_length"], tuple(TINY["image_size"]))
    p = poses(route / "test" / "queries")
    views = world._poses(p["s_m"], p["lateral_m"], p["yaw_deg"], p["zoom"], p["roll_deg"])
    lum = _luminance(world.sample(world.rgb, views)).reshape(len(views), -1).numpy()
    heat = world.sample(world.thermal, views)[:, 0].reshape(len(views), -1).numpy()
    corr = np.array([np.corrcoef(a, b)[0, 1] for a, b in zip(lum, heat)])
    assert np.abs(corr).min() < 0.3          # somewhere thermal and luminance are nearly unrelated
    assert corr.min() < -0.3 < 0.3 < corr.max()  # and the relation flips sign along the route
    # Hot objects (cars, people) exist only in the thermal scene: the facade and pavement are mapped into
    # [0.08, 0.68] (blurring cannot raise that), so every level above 0.75 is a hot object's.
    assert (world.thermal > 0.75).float().mean() > 0.002


def _features(images: torch.Tensor) -> np.ndarray:
    """Raw pixels, downsampled to 8x12, centred and unit-normalised per image."""
    x = F.interpolate(images, size=(8, 12), mode="area").reshape(len(images), -1)
    x = x - x.mean(1, keepdim=True)
    return (x / x.norm(dim=1, keepdim=True)).numpy()


def test_places_are_recognisable_within_one_modality(route):
    """Nearest neighbour by raw pixels, reference pass vs a second RGB rendering of the query poses."""
    world = RouteWorld(0, TINY["route_length"], tuple(TINY["image_size"]))
    ref = SyntheticRouteDataset(config(root=str(route))).load("test")
    p = poses(route / "test" / "queries")
    views = world._poses(p["s_m"], p["lateral_m"], p["yaw_deg"], p["zoom"], p["roll_deg"])
    second = torch.from_numpy(world.render_rgb(views, np.random.default_rng(5))).permute(0, 3, 1, 2) / 255.0
    ref_images = torch.stack([ref[i][0] for i in range(len(ref))])
    nearest = np.argmax(_features(second) @ _features(ref_images).T, axis=1)
    dist = np.hypot(p["x"][:, None] - ref.positions[None, :, 0], p["y"][:, None] - ref.positions[None, :, 1])
    recall = float(np.mean(dist[np.arange(len(dist)), nearest] < 5.0))
    chance = float(np.mean(dist < 5.0))
    assert chance < 0.25
    assert recall > max(0.6, 3 * chance)


def test_default_root_is_a_cache_folder_by_parameters(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    a, b = synthetic.route_root(config()), synthetic.route_root(config(seed=3))
    assert a.parent == tmp_path / "domadapt" / "synthetic_route" and len(a.name) == 12
    assert a != b and synthetic.route_root(config(pass_name="queries")) == a


def test_interrupted_generation_leaves_no_route(tmp_path, monkeypatch):
    def broken(cfg, out):
        (out / "test" / "database").mkdir(parents=True)
        (out / "test" / "database" / "00000@0@0@.png").write_bytes(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(synthetic, "generate_route", broken)
    with pytest.raises(KeyboardInterrupt):
        synthetic.ensure_route(config(root=str(tmp_path / "r")))
    assert list(tmp_path.iterdir()) == []


def test_existing_folder_of_other_parameters(route, tmp_path):
    with pytest.raises(DataError) as err:
        SyntheticRouteDataset(config(root=str(route), seed=4)).load("test")
    assert str(err.value) == (f"{route / 'params.json'}: the route there was generated with seed=0, these options "
                              f"ask seed=4; delete {route} or set another root")
    (tmp_path / "other").mkdir()
    with pytest.raises(DataError, match="exists but holds no synthetic route"):
        SyntheticRouteDataset(config(root=str(tmp_path / "other"))).load("test")


def test_config_checks():
    with pytest.raises(RecipeError, match="image_size"):
        config(image_size=[32])
    with pytest.raises(RecipeError, match="ref_spacing 40.0 must be at most half the route_length 60.0"):
        config(ref_spacing=40.0)
    with pytest.raises(RecipeError, match="yaw_jitter"):
        config(yaw_jitter=45.0)

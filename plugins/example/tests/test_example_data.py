"""The folder_pair_csv source: its layout, label kinds, and one DataError naming the CSV file and line per fault."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from domadapt.errors import DataError
from domadapt_example.data import FolderCSVDataset
from domadapt_example.make_demo_data import write_pair


def _image(path: Path, value: int = 128, size=(6, 5), mode="L"):
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.full((size[1], size[0]) + ((3,) if mode == "RGB" else ()), value, dtype=np.uint8)
    Image.fromarray(arr, mode=mode).save(path)


def _domain(root: Path, csv_text: str, images=("a.png", "b.png", "c.png")) -> FolderCSVDataset:
    for i, name in enumerate(images):
        _image(root / name, value=40 * (i + 1))
    root.mkdir(parents=True, exist_ok=True)
    (root / "labels.csv").write_text(csv_text)
    return FolderCSVDataset(FolderCSVDataset.Config(root=str(root)))


def _fails(source: FolderCSVDataset, line: int, *needles: str, split: str = "train") -> str:
    with pytest.raises(DataError) as err:
        source.load(split)
    message = str(err.value)
    assert f"{source.csv_path}:{line}: " in message, message
    for needle in needles:
        assert needle in message, message
    return message


def test_layout_split_column_and_integer_labels(tmp_path):
    src = _domain(tmp_path / "A", "file,label,split\na.png,2,train\nsub/b.png,0,test\nc.png,1,train\n",
                  images=("a.png", "sub/b.png", "c.png"))
    train, test = src.load("train"), src.load("test")
    assert len(train) == 2 and len(test) == 1
    image, label = train[0]
    assert image.shape == (1, 5, 6) and image.dtype == torch.float32
    assert image.max().item() == pytest.approx(40 / 255)           # 8-bit: divided by 255
    assert [train[i][1] for i in range(2)] == [2, 1] and test[0][1] == 0
    assert [train.target(i) for i in range(2)] == [2, 1]
    assert src.num_classes == 3 and src.class_names is None
    assert src.short_name == "A"


def test_class_names_get_ids_in_sorted_order_and_empty_labels_are_unlabelled(tmp_path):
    # Columns in another order, an extra column, a blank line, spaces around fields, a BOM.
    text = "\ufeffsplit, note ,label,file\ntrain,x,zebra,a.png\n\ntest,,cat, b.png \ntrain,y,,c.png\n"
    src = _domain(tmp_path / "A", text)
    assert src.class_names == ("cat", "zebra") and src.num_classes == 2
    train = src.load("train")
    assert [train.target(i) for i in range(len(train))] == [1, -1]
    assert src.load("test").target(0) == 0


def test_the_classes_option_fixes_ids_for_both_domains(tmp_path):
    (tmp_path / "A").mkdir()
    src = _domain(tmp_path / "A", "file,label,split\na.png,dog,train\nb.png,2,train\nc.png,-1,test\n")
    src = FolderCSVDataset(FolderCSVDataset.Config(root=str(src.root), classes=["cat", "dog", "emu"]))
    assert src.num_classes == 3 and src.class_names == ("cat", "dog", "emu")
    train = src.load("train")
    assert [train.target(0), train.target(1)] == [1, 2] and src.load("test").target(0) == -1


def test_rgb_images_keep_their_channels(tmp_path):
    _image(tmp_path / "A" / "rgb.png", 255, mode="RGB")
    (tmp_path / "A" / "labels.csv").write_text("file,label,split\nrgb.png,0,train\n")
    image, _ = FolderCSVDataset(FolderCSVDataset.Config(root=str(tmp_path / "A"))).load("train")[0]
    assert image.shape == (3, 5, 6) and image.min().item() == 1.0


@pytest.mark.parametrize("text,line,needles", [
    ("file,label,split\na.png,0,train\nmissing.png,1,train\n", 3, ["image 'missing.png' not found", "missing.png"]),
    ("file,label,split\na.png,0,train\nb.png,1\n", 3, ["2 field(s) but the header has 3"]),
    ("file,label,split\na.png,0,train\n\nb.png,1,val\n", 4, ["unknown split 'val'", "train, test"]),
    ("file,label,split\n,0,train\n", 2, ["the file field is empty"]),
    ("file,label,split\na.png,0,train\na.png,1,test\n", 3, ["listed already on line 2"]),
    ("file,label,split\na.png,-2,train\n", 2, ["label '-2'", "not a class id"]),
    ("file,label,split\na.png,3,train\nb.png,cat,train\n", 3, ["mixes class ids and names", "line 2"]),
    ("file,label,split\na.png,cat,train\nb.png,3,train\n", 3, ["mixes class ids and names", "line 2"]),
    ("file,label\na.png,0\n", 1, ["lacks the column(s) split", "file, label, split"]),
    ("file,label,split,split\na.png,0,train,test\n", 1, ["names the column(s) split twice"]),
    ("", 1, ["the file is empty"]),
])
def test_csv_faults_name_the_file_and_line(tmp_path, text, line, needles):
    _fails(_domain(tmp_path / "A", text), line, *needles)


def test_a_quoted_field_spanning_lines_is_reported_at_the_rows_first_line(tmp_path):
    src = _domain(tmp_path / "A", 'file,label,split\na.png,0,train\n"b\n.png",1,train\n')
    _fails(src, 3, "not found")


def test_labels_outside_the_classes_option_name_the_line(tmp_path):
    _domain(tmp_path / "A", "file,label,split\na.png,cat,train\nb.png,yak,train\nc.png,5,train\n")
    src = FolderCSVDataset(FolderCSVDataset.Config(root=str(tmp_path / "A"), classes=["cat", "dog"]))
    _fails(src, 3, "label 'yak'", "is not one of", "cat, dog")
    (tmp_path / "A" / "labels.csv").write_text("file,label,split\na.png,cat,train\nc.png,5,train\n")
    src = FolderCSVDataset(FolderCSVDataset.Config(root=str(tmp_path / "A"), classes=["cat", "dog"]))
    _fails(src, 3, "label 5", "not below the 2 classes")


def test_unknown_split_asked_for_and_empty_split(tmp_path):
    src = _domain(tmp_path / "A", "file,label,split\na.png,0,train\n")
    with pytest.raises(DataError, match=r"unknown split 'val' for folder_pair_csv .*labels\.csv.*train, test"):
        src.load("val")
    with pytest.raises(DataError, match=r"labels\.csv has no rows of split 'test'"):
        src.load("test")


def test_missing_folder_or_csv_says_what_goes_where(tmp_path):
    src = FolderCSVDataset(FolderCSVDataset.Config(root=str(tmp_path / "nothing")))
    with pytest.raises(DataError, match="is not a folder.*make_demo_data"):
        src.load("train")
    (tmp_path / "empty").mkdir()
    src = FolderCSVDataset(FolderCSVDataset.Config(root=str(tmp_path / "empty")))
    with pytest.raises(DataError, match="no labels.csv in .*file,label,split"):
        _ = src.num_classes


def test_an_unreadable_image_is_a_data_error_naming_it(tmp_path):
    src = _domain(tmp_path / "A", "file,label,split\nbad.png,0,train\n", images=())
    (tmp_path / "A" / "bad.png").write_bytes(b"not a png")
    with pytest.raises(DataError, match="bad.png"):
        src.load("train")[0]


def test_config_check_rejects_bad_class_lists():
    for classes, needle in ((["a", "a"], "twice"), (["a", "3"], "integer"), ([""], "not a class name")):
        with pytest.raises(ValueError, match=needle):
            FolderCSVDataset.Config(classes=classes).check()


def test_demo_pair_is_stratified_and_b_is_inverted(tmp_path):
    a, b = write_pair(tmp_path / "demo", train=20, test=10, size=12, seed=1)
    assert (a, b) == (tmp_path / "demo" / "A", tmp_path / "demo" / "B")
    means = {}
    files = {}
    for folder in (a, b):
        src = FolderCSVDataset(FolderCSVDataset.Config(root=str(folder)))
        assert src.num_classes == 10
        for split, count in (("train", 20), ("test", 10)):
            ds = src.load(split)
            assert len(ds) == count
            assert sorted(ds.target(i) for i in range(count)) == sorted(list(range(10)) * (count // 10))
        image, _ = src.load("train")[0]
        assert image.shape == (1, 12, 12)
        means[folder.name] = torch.stack([src.load("train")[i][0] for i in range(20)]).mean().item()
        files[folder.name] = {p.read_bytes() for p in (folder / "images").iterdir()}
    assert means["A"] < 0.4 < 0.6 < means["B"]            # light on dark, then dark on light
    # The same seed writes the same pair.
    again = write_pair(tmp_path / "again", train=20, test=10, size=12, seed=1)
    assert {p.read_bytes() for p in (again[0] / "images").iterdir()} == files["A"]
    assert (again[1] / "labels.csv").read_text() == (b / "labels.csv").read_text()
    with pytest.raises(ValueError, match="at least 10"):
        write_pair(tmp_path / "small", train=5, test=10)

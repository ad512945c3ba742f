"""The ``kaist_multispectral`` source: the KAIST multispectral passes of the MDI paper, as CSV passes.

Han et al., ICRA 2020, Sec. V-A: RGB at 9 AM as reference, thermal at 5 AM as query, prepared locally as the
CSVs of ``docs/place_data.md`` and read as :class:`~domadapt_place.data_csv.CSVPosesDataset` passes; the test
pass's image count is checked against the paper's.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from domadapt.plugin import DataError, DepthNorm, bounded, check_split

from .data_csv import CSVPosesDataset
from .data_pass import PlaceImages

__all__ = ["KAISTDataset", "KAIST_COUNTS"]

# The passes of the MDI paper's KAIST experiment (Han et al., ICRA 2020, Sec. V-A) and their image counts.
KAIST_COUNTS = {"rgb_9am": 1332, "thermal_5am": 3061}


class KAISTDataset(CSVPosesDataset):
    """The KAIST multispectral passes of the MDI paper (Han et al., ICRA 2020, Sec. V-A), as CSV passes.

    ``pass_name: rgb_9am`` is the reference map (RGB captured at 9 AM, 1,332 images in the paper) and
    ``thermal_5am`` the queries (thermal captured at 5 AM, 3,061 images), on the same campus route. The
    sequences and their GPS come from the KAIST multispectral day/night data (``docs/place_data.md`` says how
    to turn them into ``rgb_0900.csv`` / ``thermal_0500.csv``: latitude/longitude to UTM metres). The test pass's
    count is checked against the paper's (``count_check``).
    """

    @dataclass
    class Config:
        """Options of the KAIST source.

        Attributes:
            root: the prepared folder holding the CSVs (``~`` is expanded).
            pass_name: ``rgb_9am`` (reference) or ``thermal_5am`` (queries).
            rgb_csv: the CSV of the 9 AM RGB pass (test split).
            thermal_csv: the CSV of the 5 AM thermal pass (test split).
            train_rgb_csv: the CSV the RGB domain trains on; null: the test pass's images.
            train_thermal_csv: the CSV the thermal domain trains on; null: the test pass's images.
            images_dir: the folder under ``root`` the file names are relative to; null: ``root``.
            depth: how 16-bit thermal files are brought to [0, 1] (8-bit files are divided by 255); the default
                stretches each frame between its 1st and 99th percentile, the usual display of thermal frames.
            count_check: compare the test pass's count with the paper's: ``warn``, ``error`` or ``off``.
            channels: the channel count every image must have; null accepts any count the whole pass shares.
            uniform_size: require one image size across the pass.
        """

        root: str = "~/datasets/kaist_mdi"
        pass_name: Literal["rgb_9am", "thermal_5am"] = "rgb_9am"
        rgb_csv: str = "rgb_0900.csv"
        thermal_csv: str = "thermal_0500.csv"
        train_rgb_csv: str | None = None
        train_thermal_csv: str | None = None
        images_dir: str | None = None
        depth: DepthNorm = field(default_factory=lambda: DepthNorm(rule="percentile"))
        count_check: Literal["warn", "error", "off"] = "warn"
        channels: int | None = bounded(None, min=1, max=4)
        uniform_size: bool = True

    description = ("KAIST multispectral campus passes as in MDI (Han et al., ICRA 2020): RGB at 9 AM as reference "
                   "(1,332 images), thermal at 5 AM as queries (3,061 images), prepared locally as CSV poses")

    @property
    def short_name(self) -> str:
        """The pass's name in tables."""
        return {"rgb_9am": "KAIST RGB 9 AM", "thermal_5am": "KAIST thermal 5 AM"}[self.config.pass_name]

    def _csv_for(self, split: str) -> tuple[str, str]:
        c = self.config
        kind = "rgb" if c.pass_name == "rgb_9am" else "thermal"
        train = getattr(c, f"train_{kind}_csv")
        if split == "train" and train is not None:
            return train, f"train_{kind}_csv"
        return getattr(c, f"{kind}_csv"), f"{kind}_csv"

    def load(self, split: str) -> PlaceImages:
        check_split(split, "the kaist_multispectral source")
        ds = self._load_csv(split, f"KAIST {self.config.pass_name}")
        expected = KAIST_COUNTS[self.config.pass_name]
        csv_name, option = self._csv_for(split)
        if not option.startswith("train") and len(ds) != expected and self.config.count_check != "off":
            msg = (f"{Path(self.config.root).expanduser() / csv_name} lists {len(ds)} images; the MDI paper's "
                   f"{self.config.pass_name} pass has {expected} (count_check: off silences this, error makes it "
                   f"an error)")
            if self.config.count_check == "error":
                raise DataError(msg)
            warnings.warn(msg, stacklevel=2)
        return ds

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """The two prepared CSVs of ``docs/place_data.md`` with 8 rows each (``filename,x,y,frame``):
        ``rgb_0900.csv`` of flat 16x12 RGB PNGs under ``AM09/``, ``thermal_0500.csv`` of 8-bit grey ones under
        ``AM05/``; the count check is off (the paper's passes hold thousands)."""
        from .examples import write_numbered_csv_pass

        write_numbered_csv_pass(workdir, "rgb_0900.csv", "AM09/image/v_V000__I{:05d}.png", frame=True)
        write_numbered_csv_pass(workdir, "thermal_0500.csv", "AM05/image/v_V000__I{:05d}.png", frame=True, mode="L")
        return {"root": str(workdir), "pass_name": "rgb_9am", "count_check": "off"}


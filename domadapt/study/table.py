"""A study's combined table: every finished run's task rows, each cell the mean ± sample standard deviation over
seeds (a single run's own spread where it gives one), as ``study.md``, ``study.csv`` and ``study.json``.
"""

from __future__ import annotations

import csv
import io
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import RecipeError
from ..rundir import write_json
from ..tasks import PROTOCOL_TITLES
from .plan import StudyRun
from .spec import Study, Variant

__all__ = ["StudyResult"]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _spread(values: list[float], own_std: float | None) -> tuple[float, float | None]:
    if len(values) >= 2:
        return statistics.fmean(values), statistics.stdev(values)
    return values[0], own_std


@dataclass
class StudyResult:
    """The runs of a study and the combined table.

    Attributes:
        study: the study.
        out: its folder.
        runs: every variant × seed, with ``status`` and (when finished) the run's ``metrics.json``.
    """

    study: Study
    out: Path
    runs: list[StudyRun]
    paths: list[Path] = field(default_factory=list)
    cells: dict[str, dict[str, dict[str, dict[str, Any]]]] = field(init=False, repr=False)
    protocols: list[str] = field(init=False)
    metrics: list[str] = field(init=False)

    def __post_init__(self) -> None:
        finished = [r for r in self.runs if r.metrics is not None]
        seen_p: list[str] = []
        seen_m: list[str] = []
        for r in finished:
            for protocol, row in (r.metrics.get("rows") or {}).items():
                if protocol not in seen_p:
                    seen_p.append(protocol)
                seen_m += [m for m in row if m not in seen_m]
        companions = {m for m in seen_m if m.endswith("_std") and m[:-4] in seen_m}
        self.protocols = self._pick(self.study.protocols, seen_p, "table.protocols", bool(finished))
        self.metrics = self._pick(self.study.metrics, [m for m in seen_m if m not in companions], "table.metrics",
                                  bool(finished), known=seen_m)
        self.cells = {}
        for v in self.study.variants:
            done = [r for r in finished if r.variant == v.name]
            table: dict[str, dict[str, dict[str, Any]]] = {}
            for protocol in self.protocols:
                for metric in self.metrics:
                    have = [(r.seed, row) for r in done
                            for row in [(r.metrics.get("rows") or {}).get(protocol) or {}]
                            if _is_number(row.get(metric))]
                    if not have:
                        continue
                    values = [float(row[metric]) for _, row in have]
                    own = have[0][1].get(f"{metric}_std") if len(have) == 1 else None
                    mean, std = _spread(values, float(own) if _is_number(own) else None)
                    table.setdefault(protocol, {})[metric] = {
                        "seeds": [s for s, _ in have], "values": values, "mean": mean, "std": std, "n": len(have)}
            self.cells[v.name] = table

    def _pick(self, asked: list[str] | None, seen: list[str], path: str, any_finished: bool,
              known: list[str] | None = None) -> list[str]:
        if asked is None:
            return seen
        known = seen if known is None else known
        for i, name in enumerate(asked):
            if any_finished and name not in known:
                raise RecipeError(f"no finished run has {name!r}; they have: {', '.join(known) or 'nothing'}",
                                  f"{path}[{i}]", str(self.study.path))
        return list(asked)

    @property
    def failures(self) -> list[StudyRun]:
        """The runs that failed in this invocation."""
        return [r for r in self.runs if r.status == "failed"]

    def _label(self, v: Variant) -> str:
        n = sum(1 for r in self.runs if r.variant == v.name and r.metrics is not None)
        return v.label if n == len(self.study.seeds) else f"{v.label} ({n}/{len(self.study.seeds)} seeds)"

    def _cell(self, cell: dict[str, Any] | None) -> str:
        if cell is None:
            return "-"
        d = self.study.decimals
        if cell["std"] is None:
            return f"{cell['mean']:.{d}f}"
        return f"{cell['mean']:.{d}f} ± {cell['std']:.{d}f}"

    def rows(self) -> list[tuple[str, str | None, list[str]]]:
        """The table's rows as ``(label, protocol title or None, formatted cells)``, one per variant (× protocol
        when the table keeps several protocols)."""
        out = []
        several = len(self.protocols) > 1
        titles = self.study.protocol_titles
        unrun = self._unrun()
        for v in self.study.variants:
            if v.name in unrun:
                continue  # not run by default and never run: the caption names it
            shown: set[str | None] = set()
            for protocol in self.protocols:
                cells = self.cells[v.name].get(protocol, {})
                if several and not cells and any(self.cells[v.name].get(p) for p in self.protocols):
                    continue  # a protocol this variant does not run (raw images of a translation baseline)
                title = titles.get(protocol) or PROTOCOL_TITLES.get(protocol, protocol) if several else None
                if not cells and title in shown:
                    continue  # a variant without figures: one empty row per protocol title
                shown.add(title)
                out.append((self._label(v), title, [self._cell(cells.get(m)) for m in self.metrics]))
        return out

    def _unrun(self) -> list[str]:
        """The variants marked ``default: false`` that have no figures yet (left out of the table)."""
        return [v.name for v in self.study.variants if not v.default and not any(self.cells[v.name].values())]

    def _header(self) -> list[str]:
        return ["variant"] + (["protocol"] if len(self.protocols) > 1 else []) + self.metrics

    def _caption(self) -> str:
        seeds = ", ".join(str(s) for s in self.study.seeds)
        spread = "mean ± sample standard deviation over seeds" if len(self.study.seeds) > 1 else "seed"
        caption = f"{spread} {seeds}; study {self.study.name}, base recipe {self.study.recipe_path}"
        unrun = self._unrun()
        if unrun:
            caption += f"; not run (default: false, run with --only): {', '.join(unrun)}"
        return caption

    def table(self) -> Any:
        """The combined table as a :class:`rich.table.Table`."""
        from rich.table import Table

        table = Table(title=self.study.title or self.study.name, caption=self._caption())
        for i, col in enumerate(self._header()):
            table.add_column(col, justify="left" if i < len(self._header()) - len(self.metrics) else "right")
        for label, protocol, cells in self.rows():
            table.add_row(label, *([protocol] if protocol else []), *cells)
        return table

    def markdown(self) -> str:
        """The combined table as Markdown, headed by the study's title."""
        header = self._header()
        lines = [f"## {self.study.title or self.study.name}", "",
                 "| " + " | ".join(header) + " |",
                 "|" + "|".join("---" if i < len(header) - len(self.metrics) else "---:"
                                for i in range(len(header))) + "|"]
        for label, protocol, cells in self.rows():
            lines.append("| " + " | ".join([label, *([protocol] if protocol else []), *cells]) + " |")
        return "\n".join(lines + ["", self._caption().capitalize() + ".", ""])

    def csv(self) -> str:
        """The combined table as CSV: unformatted means, ``<metric>_std`` and ``<metric>_n`` columns."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(["variant", "label", "protocol"]
                        + [c for m in self.metrics for c in (m, f"{m}_std", f"{m}_n")])
        for v in self.study.variants:
            for protocol in self.protocols:
                row: list[Any] = [v.name, v.label, protocol]
                for m in self.metrics:
                    cell = self.cells[v.name].get(protocol, {}).get(m)
                    row += ["", "", 0] if cell is None else [cell["mean"], "" if cell["std"] is None else cell["std"],
                                                             cell["n"]]
                writer.writerow(row)
        return buf.getvalue()

    def to_dict(self) -> dict[str, Any]:
        """Everything ``study.json`` holds: the table's cells and every run's rows, state and timings."""
        variants = []
        for v in self.study.variants:
            runs = []
            for r in (r for r in self.runs if r.variant == v.name):
                m = r.metrics or {}
                runs.append({"seed": r.seed, "run_dir": str(r.run_dir), "state": r.state, "status": r.status,
                             "error": r.error or None, "rows": m.get("rows"),
                             "train_seconds": m.get("train_seconds"), "task_seconds": m.get("task_seconds"),
                             "wall_seconds": r.wall_seconds})
            variants.append({"name": v.name, "label": v.label, "table": self.cells[v.name], "runs": runs})
        return {"name": self.study.name, "title": self.study.title, "study_file": str(self.study.path),
                "recipe": str(self.study.recipe_path), "seeds": self.study.seeds, "out": str(self.out),
                "protocols": self.protocols, "metrics": self.metrics, "variants": variants}

    def write(self) -> list[Path]:
        """Write ``study.md``, ``study.csv`` and ``study.json`` into the study folder, each atomically."""
        self.out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, text in (("study.md", self.markdown()), ("study.csv", self.csv())):
            path = self.out / name
            tmp = path.with_name(f".{name}.tmp")
            tmp.write_text(text)
            tmp.replace(path)
            paths.append(path)
        write_json(self.out / "study.json", self.to_dict())
        self.paths = paths + [self.out / "study.json"]
        return self.paths

"""A study of place recognition over (database, query) pairs printed side by side: one row per pair, one column
per model.

A study such as ``recipes/studies/fdn_table5.yaml`` runs one two-domain model per pair of domains and one model of
all domains evaluated on every pair (the task's ``pairs``, rows ``<protocol>_<database>_<query>``); its own table
has a row per variant and protocol. This regroups the cells of its ``study.json`` (mean ± standard deviation over
seeds) by pair::

    python -m domadapt_place.side_by_side runs/fdn_table5_embedded/study.json --metric pr_auc \\
        --column "raw pixels=four_conditions:raw" --column "2-domain models=*:adapted" \\
        --column "4-domain model=four_conditions:adapted"

A column is ``LABEL=VARIANTS[:PROTOCOL]``: the variants (comma-separated; ``*`` every variant but those named by
other columns) whose cells fill it, from rows of ``PROTOCOL`` (default ``adapted``). Where several of its variants
evaluate a pair the first one's cell is shown. Without ``--column``: raw pixels (from the first variant that
reports raw rows), the variants that evaluate only some pairs together, then each variant that evaluates every
pair on its own.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["pairs_of", "side_by_side", "default_columns", "main"]


def _split_key(key: str, protocols: tuple[str, ...] = ("raw", "adapted")) -> tuple[str, str] | None:
    """``adapted_day_night`` -> ("adapted", "day_night")."""
    for p in protocols:
        if key.startswith(p + "_"):
            return p, key[len(p) + 1:]
    return None


def pairs_of(study: dict[str, Any]) -> list[str]:
    """Every pair suffix (``<database>_<query>``) the study's variants report, in the table's order."""
    out: list[str] = []
    for key in study.get("protocols") or []:
        split = _split_key(key)
        if split and split[1] not in out:
            out.append(split[1])
    return out


def default_columns(study: dict[str, Any]) -> list[tuple[str, list[str], str]]:
    """Raw pixels, the variants that evaluate only some pairs (merged), then each variant that evaluates all."""
    pairs = pairs_of(study)
    cols: list[tuple[str, list[str], str]] = []
    raw = [v["name"] for v in study["variants"] if any(k.startswith("raw_") for k in v["table"])]
    if raw:
        cols.append(("raw pixels", raw[:1], "raw"))
    partial, full = [], []
    for v in study["variants"]:
        have = {_split_key(k)[1] for k in v["table"] if _split_key(k) and _split_key(k)[0] == "adapted"}
        if have:
            (full if set(pairs) <= have else partial).append(v)
    if partial:
        cols.append((" / ".join(sorted({v["label"].split(":")[0] for v in partial})) if len(partial) > 1
                     else partial[0]["label"], [v["name"] for v in partial], "adapted"))
    cols += [(v["label"], [v["name"]], "adapted") for v in full]
    return cols


def _parse_column(text: str, names: list[str], taken: set[str]) -> tuple[str, list[str], str]:
    if "=" not in text:
        raise SystemExit(f"error: --column {text!r}: expected LABEL=VARIANTS[:PROTOCOL]")
    label, spec = text.split("=", 1)
    variants, _, protocol = spec.partition(":")
    chosen = [v.strip() for v in variants.split(",") if v.strip()]
    if chosen == ["*"]:
        chosen = [n for n in names if n not in taken]
    for v in chosen:
        if v not in names:
            raise SystemExit(f"error: --column {text!r}: unknown variant {v!r}; the study's: {', '.join(names)}")
    return label.strip(), chosen, protocol.strip() or "adapted"


def side_by_side(study: dict[str, Any], metric: str = "pr_auc", columns: list[tuple[str, list[str], str]] | None
                 = None, decimals: int = 1) -> str:
    """The Markdown table: a row per (database, query) pair, a column per ``(label, variants, protocol)``."""
    columns = columns or default_columns(study)
    by_name = {v["name"]: v for v in study["variants"]}

    def cell(names: list[str], protocol: str, pair: str) -> str:
        for n in names:
            c = (by_name[n]["table"].get(f"{protocol}_{pair}") or {}).get(metric)
            if c:
                if c.get("std") is None:
                    return f"{c['mean']:.{decimals}f}"
                return f"{c['mean']:.{decimals}f} ± {c['std']:.{decimals}f}"
        return "-"

    seeds = ", ".join(str(s) for s in study.get("seeds") or [])
    lines = [f"## {study.get('title') or study.get('name')}: {metric}", "",
             "| database → queries | " + " | ".join(label for label, _, _ in columns) + " |",
             "|---|" + "---:|" * len(columns)]
    for pair in pairs_of(study):
        shown = pair.replace("_", " → ", 1) if pair.count("_") == 1 else pair
        lines.append(f"| {shown} | " + " | ".join(cell(v, p, pair) for _, v, p in columns) + " |")
    lines += ["", f"Mean ± sample standard deviation over seeds {seeds} ({metric}, %); study {study.get('name')}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m domadapt_place.side_by_side",
                                     description="A pairs study's cells side by side: a row per (database, query) "
                                                 "pair, a column per model.")
    parser.add_argument("study_json", type=Path, help="the study folder's study.json (or the folder)")
    parser.add_argument("--metric", action="append", help="a metric of the study's table (repeatable); default "
                                                          "every metric it kept")
    parser.add_argument("--column", action="append", default=[], help="LABEL=VARIANTS[:PROTOCOL] (repeatable)")
    parser.add_argument("--decimals", type=int, default=1)
    args = parser.parse_args(argv)
    path = args.study_json / "study.json" if args.study_json.is_dir() else args.study_json
    try:
        study = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        print(f"error: {path} cannot be read: {exc}", file=sys.stderr)
        return 1
    names = [v["name"] for v in study["variants"]]
    columns, taken = [], set()
    explicit = [c for c in args.column if "=" in c and c.split("=", 1)[1].split(":")[0].strip() != "*"]
    for c in explicit:
        taken |= set(_parse_column(c, names, set())[1])
    for c in args.column:
        columns.append(_parse_column(c, names, taken))
    for metric in args.metric or study.get("metrics") or ["pr_auc"]:
        print(side_by_side(study, metric, columns or None, args.decimals))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

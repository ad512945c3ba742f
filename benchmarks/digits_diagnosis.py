"""Where does a head adaptation method lose target accuracy on the digits?  A diagnosis of finished runs, not a
benchmark.

    python benchmarks/digits_diagnosis.py runs/digits_table3/sbadagan/seed1 runs/digits_table3/drcn/seed2 ...

Each argument is a finished ``classification`` run of one head (one protocol, ``task.repeats: 1``; a
``head_adaptation`` head or a plain one such as ``source_only``) whose checkpoint is kept (``task.checkpoint_heads``,
the default). The run is copied to a temporary directory and resumed there: nothing
trains (its checkpoints say finished), and the head, the method's networks and the head's inputs are taken from
the task as it scores them. The original directory is not written. It prints the CPU, then one JSON line a run:

* ``scored``: the target test accuracy of the scored predictor, recomputed (it equals the run's
  ``metrics.json``; a check that the diagnosis reads the run that was measured). Every network is run at the
  run's precision (bf16 autocast where ``metrics.json`` says bf16; the judges train in fp32).
* ``source_predictor_on_source_test`` (head adaptation runs): the source test accuracy of the method's
  ``source_predictor``, what the digits task reports as ``source_test_accuracy`` (runs measured before that
  contract point scored the target-side predictor there, which differs for ``sbadagan``).
* ``batchnorm``: the head (the network the task scores where that is the head itself) scored on the target and
  the source test digits with its running BatchNorm statistics as trained, and re-estimated, its weights fixed,
  over the clean target train images (``target_stats``) or the source train images (``source_stats``).
* ``translation`` (methods with a source-to-target and a target-to-source generator: ``sbadagan``'s ``G_st`` /
  ``G_ts``, ``cycada``'s ``G_ST`` / ``G_TS``): does a translated digit keep its class? Two judges, SE digits
  classifiers trained here on the labelled target train split and on the source train split (8 epochs, Adam 1e-3,
  batch 64, seed 0; their own test accuracies are printed), score ``G_st`` of the source test digits against the
  source labels and ``G_ts`` of the target test digits against the target labels (noise at its mean, zero);
  ``map`` is the class each source class is most often judged as, and its share.
* ``parts`` (``sbadagan``): the fused predictor's two classifiers alone, ``C_t(x)`` and ``C_s(G_ts(x))``, the
  source classifier on untranslated images, ``C_s(x)``, and the head on translated ones, ``C_t(G_st(x))``, on both
  test splits.

The judges read the target train labels, which no method of the table reads: they are a measuring instrument
for this diagnosis, and no figure printed here selects or tunes anything. Prints numbers; asserts nothing.
"""
from __future__ import annotations

import argparse
import copy
import json
import shutil
import sys
import tempfile
from pathlib import Path

import torch
import torch.nn.functional as F

from domadapt import adaptation as _adaptation
from domadapt import api

try:
    from domadapt_digits import task as _digits_task
    from domadapt_digits.metrics import confusion_matrix
    from domadapt_digits.nets import create_classifier
except ImportError:  # pragma: no cover - the digits plugin is not installed
    sys.exit("digits_diagnosis needs the digits plugin: pip install -e plugins/digits")


class _Capture:
    """Takes the inputs, the method and the scored network of the head that a resumed run scores."""

    def __init__(self):
        self.data = self.task = self.env = self.method = self.net = self.head = None
        self._fit = _digits_task.ClassificationTask._fit_and_score
        self._finish = _adaptation.AdaptationLoop.finish
        self._create = _digits_task.create_classifier

    def __enter__(self):
        capture = self

        def fit_and_score(task, env, protocol, data, *args, **kwargs):
            capture.task, capture.env, capture.data = task, env, data
            return capture._fit(task, env, protocol, data, *args, **kwargs)

        def finish(loop):
            net, history = capture._finish(loop)
            capture.method, capture.net = loop.method, net
            return net, history

        def create(*args, **kwargs):
            capture.head = capture._create(*args, **kwargs)
            return capture.head

        _digits_task.ClassificationTask._fit_and_score = fit_and_score
        _adaptation.AdaptationLoop.finish = finish
        _digits_task.create_classifier = create
        return self

    def __exit__(self, *exc):
        _digits_task.ClassificationTask._fit_and_score = self._fit
        _adaptation.AdaptationLoop.finish = self._finish
        _digits_task.create_classifier = self._create


_BF16 = {"on": False}  # the run's precision: its heads were scored under bf16 autocast where it ran in bf16


def _autocast():
    return torch.autocast("cpu", dtype=torch.bfloat16, enabled=_BF16["on"])


def predict(net: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    net.eval()
    with torch.no_grad(), _autocast():
        return torch.cat([net(b).float().argmax(1) for b in x.split(256)])


def accuracy(pred: torch.Tensor, y: torch.Tensor) -> float:
    return round(float((pred == y).double().mean()) * 100.0, 1)


def restat(net: torch.nn.Module, x: torch.Tensor) -> torch.nn.Module:
    """A copy of ``net`` whose BatchNorm running statistics are the plain average over ``x`` (batches of 64)."""
    net = copy.deepcopy(net).float()
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.reset_running_stats()
            m.momentum = None  # a cumulative average
    net.train()
    with torch.no_grad(), _autocast():
        for b in x.split(64):
            net(b)
    return net.eval()


def train_judge(x: torch.Tensor, y: torch.Tensor, epochs: int, num_classes: int) -> torch.nn.Module:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        net = create_classifier("se", in_channels=x.shape[1], num_classes=num_classes, image_size=tuple(x.shape[-2:]))
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        order = torch.Generator().manual_seed(0)
        for _ in range(epochs):
            net.train()
            for idx in torch.randperm(len(x), generator=order).split(64):
                opt.zero_grad()
                F.cross_entropy(net(x[idx]), y[idx]).backward()
                opt.step()
    return net.eval()


def class_map(pred: torch.Tensor, y: torch.Tensor, num_classes: int) -> dict[str, list]:
    cm = confusion_matrix(pred.cpu(), y, num_classes)
    return {str(c): [int(cm[c].argmax()), round(float(cm[c].max() / cm[c].sum().clamp(min=1)) * 100.0, 1)]
            for c in range(num_classes)}


def translators(method) -> tuple[torch.nn.Module, torch.nn.Module] | None:
    for st, ts in (("G_st", "G_ts"), ("G_ST", "G_TS")):
        if hasattr(method, st) and hasattr(method, ts):
            return getattr(method, st).float().eval(), getattr(method, ts).float().eval()
    return None


def diagnose(run: Path, judges: dict, judge_epochs: int) -> dict:
    metrics = json.loads((run / "metrics.json").read_text())
    if metrics.get("device", "cpu") != "cpu":
        raise SystemExit(f"{run} ran on {metrics.get('device')}; this diagnosis reads CPU runs")
    _BF16["on"] = metrics.get("precision") == "bf16"
    with tempfile.TemporaryDirectory(prefix="digits_diagnosis_") as tmp:
        work = Path(tmp) / run.name
        shutil.copytree(run, work)
        with _Capture() as cap:
            api.fit(work / "recipe.yaml", run_dir=work, resume=True, show_progress=False, log=lambda *a, **k: None)
    if cap.head is None or cap.data is None:
        raise SystemExit(f"{run}: no classification head was scored")
    # A head adaptation method's scored network (a teacher, a fused predictor), else the plain head.
    d, method = cap.data, cap.method
    net = (cap.net if cap.net is not None else cap.head).float()
    num_classes = int(max(d.train_y.max(), d.test_y.max())) + 1
    name = next(iter(metrics["rows"]))
    out = {"run": str(run), "row": name, "measured": round(metrics["rows"][name]["accuracy"], 1),
           "scored": accuracy(predict(net, d.test_x), d.test_y)}
    head = getattr(net, "head", net)  # a fused predictor's head, else the scored net
    target_train = d.target_x if d.target_x is not None else cap.task._load(cap.env, "B", "train")[0].float()
    t_stats, s_stats = restat(head, target_train), restat(head, d.train_x)
    out["batchnorm"] = {split: {"trained": accuracy(predict(head, x), y),
                                "target_stats": accuracy(predict(t_stats, x), y),
                                "source_stats": accuracy(predict(s_stats, x), y)}
                        for split, (x, y) in (("target_test", (d.test_x, d.test_y)),
                                              ("source_test", (d.source_test_x, d.source_test_y)))}
    if method is not None:
        # What the task now scores on the source test digits (HeadAdaptation.source_predictor).
        out["source_predictor_on_source_test"] = accuracy(predict(method.source_predictor(cap.head).float(),
                                                                  d.source_test_x), d.source_test_y)
    pair = translators(method) if method is not None else None
    if pair is not None:
        if not judges:
            tx, ty = cap.task._load(cap.env, "B", "train")
            judges["target"] = train_judge(tx.float(), ty.long(), judge_epochs, num_classes)
            judges["source"] = train_judge(d.train_x, d.train_y, judge_epochs, num_classes)
            judges["accuracy"] = {"target_judge_on_target_test": accuracy(predict(judges["target"], d.test_x),
                                                                          d.test_y),
                                  "source_judge_on_source_test": accuracy(predict(judges["source"], d.source_test_x),
                                                                          d.source_test_y)}
        g_st, g_ts = pair
        with torch.no_grad(), _autocast():
            fake_t = torch.cat([g_st(b) for b in d.source_test_x.split(256)])
            fake_s = torch.cat([g_ts(b) for b in d.test_x.split(256)])
        p_t, p_s = predict(judges["target"], fake_t), predict(judges["source"], fake_s)
        out["translation"] = {"judges": judges["accuracy"],
                              "G_st_keeps_class": accuracy(p_t, d.source_test_y),
                              "G_ts_keeps_class": accuracy(p_s, d.test_y),
                              "G_st_map": class_map(p_t, d.source_test_y, num_classes),
                              "G_ts_map": class_map(p_s, d.test_y, num_classes)}
    if hasattr(net, "source_classifier") and hasattr(net, "translator"):
        c_s, g_ts = net.source_classifier.float().eval(), net.translator.float().eval()
        g_st = pair[0] if pair is not None else None
        with torch.no_grad(), _autocast():
            def via(classifier, translator, x):
                return torch.cat([classifier(translator(b)).float().argmax(1) for b in x.split(256)])
            out["parts"] = {split: {"C_t(x)": accuracy(predict(net.head, x), y),
                                    "C_s(G_ts(x))": accuracy(via(c_s, g_ts, x), y),
                                    "C_s(x)": accuracy(predict(c_s, x), y),
                                    **({"C_t(G_st(x))": accuracy(via(net.head, g_st, x), y)} if g_st is not None
                                       else {})}
                            for split, (x, y) in (("target_test", (d.test_x, d.test_y)),
                                                  ("source_test", (d.source_test_x, d.source_test_y)))}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished classification runs of one head each")
    parser.add_argument("--judge-epochs", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    from domadapt.hardware import cpu_summary
    print(f"cpu: {cpu_summary()}", flush=True)  # the figures below were computed on it
    judges: dict = {}
    for run in args.runs:
        if not (run / "metrics.json").is_file():
            raise SystemExit(f"{run}: no metrics.json; pass a finished run directory")
        print(json.dumps(diagnose(run, judges, args.judge_epochs)), flush=True)


if __name__ == "__main__":
    main()

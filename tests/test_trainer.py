"""Trainer behaviour: exact resumption, NaN stop, checkpoints, precision and memory format, data parallel."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from domadapt import registry
from domadapt.api import fit, prepare_run_dir
from domadapt.data.base import TensorImages
from domadapt.errors import CheckpointError, DataError, TrainingError
from domadapt.losses.base import ConstraintLoss
from domadapt.recipe import parse_recipe
from domadapt.testing import SyntheticShapes, ddp_fit, tiny_recipe_data
from domadapt.train.checkpoint import load_checkpoint, save_checkpoint
from domadapt.train.trainer import DiscriminatorStep, GeneratorStep, Trainer, build_method, load_method


def _losses_by_step(run_dir: Path) -> dict[int, dict[str, float]]:
    out = {}
    for line in (run_dir / "metrics.jsonl").read_text().splitlines():
        rec = json.loads(line)
        out[rec["step"]] = {k: v for k, v in rec.items() if k not in ("pairs_per_s",)}
    return out


def _train(tmp_path: Path, name: str, data: dict, **kw) -> tuple[Trainer, Path]:
    recipe = parse_recipe(data)
    run = tmp_path / name
    if not kw.get("resume"):
        prepare_run_dir(run, recipe)
    trainer = Trainer(recipe, run, show_progress=False, **kw)
    trainer.fit()
    return trainer, run


def test_resumed_run_reproduces_the_uninterrupted_run(tmp_path):
    data = tiny_recipe_data()
    _, full = _train(tmp_path, "full", data)
    # Interrupted after step 5; the last checkpoint is at step 4 (checkpoint_every = 2), so step 5 is redone.
    _, part = _train(tmp_path, "part", data, stop_at_step=5)
    assert load_checkpoint(part / "checkpoints" / "last.pt")["step"] == 4
    _train(tmp_path, "part", data, resume=True)
    expected = _losses_by_step(full)
    lines = [json.loads(line) for line in (part / "metrics.jsonl").read_text().splitlines()]
    resumed = {rec["step"]: rec for rec in lines[5:]}  # the records written after resuming
    assert sorted(resumed) == list(range(5, 13))
    for step, rec in resumed.items():
        for key, value in expected[step].items():
            assert rec[key] == pytest.approx(value, rel=1e-6, abs=1e-7), (step, key)
    a = load_checkpoint(full / "checkpoints" / "last.pt")["method"]
    b = load_checkpoint(part / "checkpoints" / "last.pt")["method"]
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)


class _NanAtStep3(ConstraintLoss):
    needs = ("x_a",)
    calls = 0

    def forward(self, ctx):
        type(self).calls += 1
        value = ctx.x_a.new_tensor(float("nan") if type(self).calls == 3 else 0.0)
        return {"A": value}


def test_nan_loss_stops_with_a_clear_message_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    registry.register("losses", "nan_at_3", _NanAtStep3, distribution="tests")
    _NanAtStep3.calls = 0
    data = tiny_recipe_data()
    data["losses"]["nan_at_3"] = {"weight": 1.0}
    with pytest.raises(TrainingError) as info:
        _train(tmp_path, "nan", data)
    message = str(info.value)
    assert "step 3" in message and "nan" in message and "nan_at_3_A" in message
    assert "last good checkpoint" in message
    state = load_checkpoint(tmp_path / "nan" / "checkpoints" / "last.pt")
    assert state["step"] == 2  # written before the bad step, and intact
    registry.refresh(registrations=True)


class _PerImage(ConstraintLoss):
    needs = ("x_a",)

    def forward(self, ctx):
        return {"A": ctx.x_a.flatten(1).mean(1) * 0}  # one value an image: not reduced to a scalar


class _ReadsMore(ConstraintLoss):
    needs = ("x_a",)

    def forward(self, ctx):
        return {"A": (ctx.x_a.mean() + ctx.x_ab.mean()) * 0}  # x_ab is not declared


@pytest.mark.parametrize("loss, message", [
    (_PerImage, "loss 'broken' gave term 'A' as a tensor of shape (2,), not a scalar tensor; reduce it (for example "
                ".mean() over the batch) in the loss"),
    (_ReadsMore, "loss 'broken' read context tensor 'x_ab', which it does not declare (its needs: x_a); add it to "
                 "the loss's needs (or needs_for)"),
], ids=["a term that is not a scalar", "a read it does not declare"])
def test_a_loss_breaking_its_contract_is_stopped_on_the_first_step_naming_it(tmp_path, loss, message):
    registry.register("losses", "broken", loss, distribution="tests")
    try:
        data = tiny_recipe_data()
        data["losses"]["broken"] = {"weight": 1.0}
        with pytest.raises(TrainingError) as info:
            _train(tmp_path, "broken", data)
        assert str(info.value) == message
    finally:
        registry.refresh(registrations=True)


class _Shapes255(SyntheticShapes):
    """Squares and discs as 8-bit values (0-255): a source that forgot to divide by 255."""

    def load(self, split):
        data = super().load(split)
        return TensorImages(data.images * 255, data.labels)


def test_a_source_giving_8_bit_values_is_said_on_the_first_batch_not_trained_on(tmp_path):
    registry.register("datasets", "shapes_255", _Shapes255, distribution="tests")
    try:
        data = tiny_recipe_data()
        data["data"]["target"] = {**data["data"]["target"], "name": "shapes_255"}
        with pytest.raises(DataError) as info:
            fit(parse_recipe(data), tmp_path / "run", show_progress=False)
        message = str(info.value)
        assert "'shapes_255' (domain B)" in message and "[0, 1]" in message and "255" in message
        assert not (tmp_path / "run").exists()  # nothing trained, nothing left behind
    finally:
        registry.refresh(registrations=True)


@pytest.mark.parametrize("channels_last", [True, False])
def test_loaded_method_encodes_exactly_as_the_fitted_one_under_bf16(tmp_path, channels_last):
    # `domadapt eval` must reproduce the fit's table: the reloaded nets take the layout they trained in, since
    # bf16 convolutions round differently per layout.
    data = tiny_recipe_data()
    data["train"].update(precision="bf16", channels_last=channels_last)
    trainer, run = _train(tmp_path, "run", data)
    loaded = load_method(trainer.recipe, run, "cpu")
    # Conv weights whose layout is unambiguous (more than one input channel, kernels larger than 1x1).
    layouts = {p.is_contiguous(memory_format=torch.channels_last) for p in loaded.parameters() if p.ndim == 4
               and p.shape[1] > 1 and p.shape[2] * p.shape[3] > 1}
    assert layouts == {channels_last}
    x = torch.rand(5, 1, 16, 16) * 2 - 1
    with torch.no_grad(), torch.autocast("cpu", torch.bfloat16):
        assert torch.equal(loaded.encode(x, "B"), trainer.method.encode(x, "B"))


def test_checkpoints_load_with_weights_only_and_refuse_code(tmp_path):
    good = save_checkpoint(tmp_path / "c.pt", {"step": 3, "w": torch.ones(2)})
    assert load_checkpoint(good)["step"] == 3
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed away

    class Evil:
        def __reduce__(self):
            return (os.system, ("echo owned > " + str(tmp_path / "owned"),))

    torch.save({"format": 1, "x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "evil.pt")
    assert not (tmp_path / "owned").exists()
    (tmp_path / "trunc.pt").write_bytes(good.read_bytes()[:50])
    with pytest.raises(CheckpointError, match="trunc.pt"):
        load_checkpoint(tmp_path / "trunc.pt")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def _one_step_terms(data: dict, precision: str = "fp32", channels_last: bool = False) -> dict[str, float]:
    data = dict(data)
    data["train"] = {**data["train"], "precision": precision, "channels_last": channels_last}
    recipe = parse_recipe(data)
    method = build_method(recipe)
    if channels_last:
        method = method.to(memory_format=torch.channels_last)
    losses = [(s.name, s.weight, s.cls(s.config)) for s in recipe.losses]
    gen, disc = GeneratorStep(method, losses), DiscriminatorStep(method, losses)
    g = torch.Generator().manual_seed(0)
    x_a = torch.rand(2, 1, 16, 16, generator=g) * 2 - 1
    x_b = torch.rand(2, 1, 16, 16, generator=g) * 2 - 1
    if channels_last:
        x_a, x_b = (x.contiguous(memory_format=torch.channels_last) for x in (x_a, x_b))
    from domadapt.train.precision import resolve_precision
    prec = resolve_precision(precision, torch.device("cpu"))
    with prec.autocast():
        total, terms, ctx = gen(x_a, x_b)
        d_total, d_terms = disc(ctx)
    scale = float(torch.nn.functional.pairwise_distance(ctx.f_a.detach().float().flatten(1), ctx.f_b.detach().float().flatten(1)).mean())
    return {"total": float(total.detach()), "d_total": float(d_total.detach()), "scale": scale,
            **{k: float(v) for k, v in terms.items()}}


def test_bf16_autocast_and_channels_last_match_fp32():
    data = tiny_recipe_data(method={"name": "mdi", "ngf": 8, "nef": 8, "ndf": 8, "n_blocks": 2,
                                    "invariant_blocks": 3, "n_layers_d": 2})
    ref = _one_step_terms(data)
    cl = _one_step_terms(data, channels_last=True)
    for k in ref:  # the same maths in another memory layout: fp32 rounding only
        assert cl[k] == pytest.approx(ref[k], rel=1e-4, abs=1e-5), k
    bf = _one_step_terms(data, precision="bf16", channels_last=True)
    # bf16 keeps 8 mantissa bits. Stated tolerance: 5 % relative (0.02 absolute for terms near zero); the
    # triplet hinge is a difference of two feature distances, so its error is bounded relative to those
    # distances (2 % of their scale), and the total inherits it.
    for k in ref:
        if k.startswith("triplet_divs") or k == "total":
            assert abs(bf[k] - ref[k]) <= 0.02 * ref["scale"] + 0.05 * abs(ref[k]), k
        else:
            assert bf[k] == pytest.approx(ref[k], rel=0.05, abs=0.02), k


def _generator_step_grads(data: dict, batch: int, channels_last: bool) -> torch.Tensor:
    recipe = parse_recipe(data)
    torch.manual_seed(0)
    method = build_method(recipe)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    method = method.to(memory_format=fmt)
    gen = GeneratorStep(method, [(s.name, s.weight, s.cls(s.config)) for s in recipe.losses])
    g = torch.Generator().manual_seed(1)
    x_a, x_b = ((torch.rand(batch, 1, 16, 16, generator=g) * 2 - 1).contiguous(memory_format=fmt) for _ in range(2))
    total, _, _ = gen(x_a, x_b)
    total.backward()
    return torch.cat([p.grad.flatten() for p in gen.parameters() if p.grad is not None])


@pytest.mark.parametrize("batch", [1, 2])
def test_channels_last_generator_step_has_the_gradients_of_the_contiguous_one(batch):
    # At batch 1 PyTorch's own instance norm got these wrong in a channels-last generator (see nets.InstanceNorm2d)
    data = tiny_recipe_data(method={"name": "mdi", "ngf": 8, "nef": 8, "ndf": 8, "n_blocks": 2,
                                    "invariant_blocks": 3, "n_layers_d": 2})
    ref = _generator_step_grads(data, batch, channels_last=False)
    cl = _generator_step_grads(data, batch, channels_last=True)
    assert ref.norm() > 0
    assert (cl - ref).norm() <= 1e-4 * ref.norm()



def test_two_process_ddp_on_cpu_matches_one_process_with_the_same_global_batch(tmp_path):
    data = tiny_recipe_data()
    data["losses"]["adversarial"] = {"weight": 1.0, "pool_size": 0}  # pools are per process; keep them out
    data["train"] = {**data["train"], "epochs": 1, "decay_epochs": 0, "checkpoint_every": 100}
    single = dict(data, train={**data["train"], "batch_size": 2})
    _, run_single = _train(tmp_path, "single", single)

    ddp = dict(data, train={**data["train"], "batch_size": 1})
    recipe_file = tmp_path / "ddp.yaml"
    recipe_file.write_text(yaml.safe_dump(ddp))
    run_ddp = tmp_path / "ddp"
    ddp_fit(recipe_file, run_ddp)
    a = load_checkpoint(run_single / "checkpoints" / "last.pt")
    b = load_checkpoint(run_ddp / "checkpoints" / "last.pt")
    assert a["steps_per_epoch"] == b["steps_per_epoch"] == 6
    # Adam moves every weight by at most about lr a step whatever its gradient, and conv biases in front of
    # instance norm have a true gradient of zero (rounding noise only), so weights can only be compared to
    # 2 * lr * steps here; the gradient-level test below is the exact check.
    init = build_method(parse_recipe(single)).state_dict()
    for k, v in a["method"].items():
        assert (v - b["method"][k]).abs().max() <= 2 * 2e-4 * 6, k
    assert any(not torch.equal(v, init[k]) for k, v in b["method"].items())


def test_two_nodes_on_one_machine_give_the_one_node_result_of_the_same_world_size(tmp_path):
    """torchrun --nnodes 2 (node ranks 0 and 1 on localhost, one process each) trains as one node of two
    processes does: the same ranks see the same shards, so the checkpoints are equal."""
    import os
    import subprocess

    from domadapt.testing import DDP_ENV, ddp_fit_command, free_port

    data = tiny_recipe_data()
    data["losses"]["adversarial"] = {"weight": 1.0, "pool_size": 0}
    data["train"] = {**data["train"], "epochs": 1, "decay_epochs": 0, "checkpoint_every": 100, "batch_size": 1}
    recipe_file = tmp_path / "ddp.yaml"
    recipe_file.write_text(yaml.safe_dump(data))
    ddp_fit(recipe_file, tmp_path / "one_node")
    port, env = free_port(), {**os.environ, **DDP_ENV}
    nodes = [subprocess.Popen(ddp_fit_command(recipe_file, tmp_path / "two_nodes", processes=1, nnodes=2,
                                              node_rank=rank, port=port),
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for rank in (0, 1)]
    outputs = [node.communicate(timeout=300)[0] for node in nodes]
    assert [node.returncode for node in nodes] == [0, 0], outputs[0][-2000:] + outputs[1][-2000:]
    a = load_checkpoint(tmp_path / "one_node" / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "two_nodes" / "checkpoints" / "last.pt")
    assert a["steps_per_epoch"] == b["steps_per_epoch"] == 6 and a["step"] == b["step"]
    for k, v in a["method"].items():
        assert torch.equal(v, b["method"][k]), k
    assert any(not torch.equal(v, init) for v, init in zip(a["method"].values(),
                                                           build_method(parse_recipe(data)).state_dict().values()))


def _tiny_generator_step(data: dict, seed: int = 0):
    """The generator step of a tiny recipe and a fixed batch of two 16x16 pairs."""
    recipe = parse_recipe(data)
    method = build_method(recipe)
    losses = [(s.name, s.weight, s.cls(s.config)) for s in recipe.losses]
    g = torch.Generator().manual_seed(seed)
    x_a, x_b = torch.rand(2, 1, 16, 16, generator=g) * 2 - 1, torch.rand(2, 1, 16, 16, generator=g) * 2 - 1
    return method, losses, GeneratorStep(method, losses), x_a, x_b


def _ddp_gradients(rank: int, world: int, init_file: str, out_dir: str) -> None:
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    method, losses, step, x_a, x_b = _tiny_generator_step(tiny_recipe_data())
    for _, _, loss in losses:
        for pool in getattr(loss, "pools", {}).values():
            pool.size = 0
    gen = torch.nn.parallel.DistributedDataParallel(step)
    for p in method.D_A.parameters():
        p.requires_grad_(False)
    for p in method.D_B.parameters():
        p.requires_grad_(False)
    total, _, _ = gen(x_a[rank:rank + 1], x_b[rank:rank + 1])
    total.backward()
    grads = {n: p.grad.clone() for n, p in gen.module.named_parameters()}
    torch.save(grads, Path(out_dir) / f"grads{rank}.pt")
    dist.destroy_process_group()


def test_ddp_averages_gradients_like_one_process_with_the_whole_batch(tmp_path):
    torch.multiprocessing.spawn(_ddp_gradients, args=(2, str(tmp_path / "init"), str(tmp_path)), nprocs=2)
    _, _, gen, x_a, x_b = _tiny_generator_step(tiny_recipe_data())
    total, _, _ = gen(x_a, x_b)
    total.backward()
    # Biases in front of instance norm have a true gradient of zero (rounding noise only), so differences are
    # measured against the largest gradient of the whole model.
    scale = max(float(p.grad.abs().max()) for p in gen.parameters())
    for rank in (0, 1):
        grads = torch.load(tmp_path / f"grads{rank}.pt", weights_only=True)
        for n, p in gen.named_parameters():
            assert (grads[n] - p.grad).abs().max() <= 1e-4 * scale, n


@pytest.mark.parametrize("level,channels_last", [("norms", False), ("norms", True), ("convs", False),
                                                  ("convs", True), ("blocks", False), ("nets", False)])
def test_activation_checkpointing_computes_the_same_step(level, channels_last):
    def grads(checkpoint: str):
        data = tiny_recipe_data()
        data["method"] = {**data["method"], "checkpoint": checkpoint}
        method, _, gen, x_a, x_b = _tiny_generator_step(data, seed=1)
        if channels_last:
            method.to(memory_format=torch.channels_last)
            x_a, x_b = (x.contiguous(memory_format=torch.channels_last) for x in (x_a, x_b))
        total, _, _ = gen(x_a, x_b)
        total.backward()
        return float(total.detach()), {n: p.grad.clone() for n, p in gen.named_parameters()}

    total_ref, ref = grads("none")
    total_ck, ck = grads(level)
    assert total_ck == pytest.approx(total_ref, rel=1e-6)
    scale = max(float(g.abs().max()) for g in ref.values())
    for n in ref:
        if level == "norms":  # other rounding (the norms' gradients from their outputs), and a conv bias before an
            # instance norm has a gradient of zero but for rounding: within 1e-5 of the largest gradient
            assert float((ck[n] - ref[n]).abs().max()) <= 1e-5 * scale, n
        else:
            assert torch.allclose(ck[n], ref[n], rtol=1e-4, atol=1e-7), n


def test_checkpointing_nets_keeps_fewer_tensors_for_backward():
    """Each level must actually hold less for the backward pass: count the bytes autograd saves in a G step."""
    def saved_bytes(checkpoint: str) -> int:
        data = tiny_recipe_data()
        data["method"] = {**data["method"], "checkpoint": checkpoint}
        _, _, gen, x_a, x_b = _tiny_generator_step(data, seed=1)
        storages = {}

        def pack(t):
            storages[t.untyped_storage().data_ptr()] = t.untyped_storage().nbytes()
            return t

        with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
            gen(x_a, x_b)
        return sum(storages.values())

    none, norms, convs, blocks, nets = (saved_bytes(level) for level in ("none", "norms", "convs", "blocks", "nets"))
    assert nets < blocks < norms < convs < none


def test_checkpointing_convs_recomputes_no_convolution():
    """``convs`` keeps the convolutions' outputs and ``norms`` their inputs' sources: their forward and backward do
    the FLOPs of no checkpointing, while ``blocks`` recomputes each block's convolutions."""
    from torch.utils.flop_counter import FlopCounterMode

    def flops(checkpoint: str) -> int:
        data = tiny_recipe_data()
        data["method"] = {**data["method"], "checkpoint": checkpoint}
        _, _, gen, x_a, x_b = _tiny_generator_step(data, seed=1)
        with FlopCounterMode(display=False) as counter:
            gen(x_a, x_b)[0].backward()
        return counter.get_total_flops()

    none, norms, convs, blocks = (flops(level) for level in ("none", "norms", "convs", "blocks"))
    assert norms == convs == none < blocks


def test_learning_rate_is_constant_then_decays_linearly_like_cyclegan():
    data = tiny_recipe_data()
    data["train"] = {**data["train"], "epochs": 6, "decay_epochs": 3}
    trainer = Trainer(parse_recipe(data), "unused", show_progress=False)
    # CycleGAN's linear policy with n_epochs = 3, n_epochs_decay = 3: 1 - max(0, e + 1 - 3) / 4.
    assert [trainer._lr_factor(e) for e in range(6)] == [1.0, 1.0, 1.0, 0.75, 0.5, 0.25]


def test_cyclegan_baseline_trains_and_translates(tmp_path):
    data = tiny_recipe_data(method={"name": "cyclegan", "ngf": 4, "ndf": 4, "n_blocks": 1, "n_layers_d": 2},
                            losses={"adversarial": {}, "cycle": {"weight": 10.0}, "identity": {"weight": 5.0}})
    trainer, run = _train(tmp_path, "cg", data)
    x = torch.rand(3, 1, 16, 16) * 2 - 1
    method = trainer.method
    assert torch.equal(method.encode(x, "A"), x)  # translate: target (default) leaves source images as they are
    with torch.no_grad():
        assert torch.allclose(method.encode(x, "B"), method.G_BA(x))
    assert "identity_A" in json.loads((run / "metrics.jsonl").read_text().splitlines()[-1])



def _skip_unless_triton_is_there_to_keep_out():
    if torch.cuda.is_available():
        pytest.skip("a GPU is visible: triton is wanted here")
    import importlib.metadata
    try:  # installed with the CUDA wheels; without it there is nothing to keep out
        importlib.metadata.distribution("triton")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("triton is not installed")


_TRITON_PROBE = """
import sys, torch
from domadapt.train.precision import skip_unusable_triton
kept_out = skip_unusable_triton()
import torch._dynamo  # what torch.optim imports on its first step
from torch.utils._triton import has_triton_package
print(kept_out, has_triton_package(), sys.modules.get("triton") is not None)
"""


@pytest.mark.parametrize("keep", ["", "1"])
def test_triton_is_kept_out_of_a_process_without_a_gpu_unless_asked(keep):
    _skip_unless_triton_is_there_to_keep_out()
    env = {**os.environ, "DOMADAPT_KEEP_TRITON": keep}
    out = subprocess.run([sys.executable, "-c", _TRITON_PROBE], capture_output=True, text=True, env=env,
                         check=True).stdout.split()
    assert out == (["True", "False", "False"] if not keep else ["False", "True", "True"])


_FIT_TRITON_PROBE = """
import sys, tempfile
from domadapt.api import fit
from domadapt.recipe import parse_recipe
from domadapt.testing import tiny_recipe_data
data = tiny_recipe_data()
data["train"].update({"epochs": 1, "decay_epochs": 0, "steps_per_epoch": 1, "device": "cpu", "report": False})
data.pop("task", None)
fit(parse_recipe(data), tempfile.mkdtemp() + "/run", log=lambda *a, **k: None)
print("torchvision" in sys.modules, "torch._dynamo" in sys.modules, sys.modules.get("triton") is not None)
"""


def test_a_whole_fit_keeps_triton_out_although_its_data_pipeline_imports_torchvision():
    """torchvision imports torch._dynamo, which imports triton: the data pipeline's import of torchvision came
    before the trainer's own call, so every fit without a GPU had triton loaded (about 75 MB resident)."""
    _skip_unless_triton_is_there_to_keep_out()
    env = {k: v for k, v in os.environ.items() if k != "DOMADAPT_KEEP_TRITON"}
    out = subprocess.run([sys.executable, "-c", _FIT_TRITON_PROBE], capture_output=True, text=True, env=env,
                         check=True).stdout.split()
    assert out[-3:] == ["True", "True", "False"]


def test_adam_is_fused_where_the_device_has_the_kernel_and_steps_like_the_default():
    from domadapt.train.trainer import make_adam
    torch.manual_seed(0)
    start = torch.randn(1000)
    params = {}
    for name in ("fused", "default"):
        p = torch.nn.Parameter(start.clone())
        opt = (make_adam([p], 2e-4, (0.5, 0.999), torch.device("cpu")) if name == "fused"
               else torch.optim.Adam([p], lr=2e-4, betas=(0.5, 0.999)))
        assert opt.defaults["fused"] is (True if name == "fused" else None)
        gen = torch.Generator().manual_seed(1)
        for _ in range(20):
            p.grad = torch.randn(1000, generator=gen)
            opt.step()
        params[name] = p.detach()
    assert (params["fused"] - start).abs().max() > 1e-3  # it moved
    torch.testing.assert_close(params["fused"], params["default"], atol=1e-6, rtol=0)


def test_losses_are_moved_to_the_runs_device(tmp_path, monkeypatch):
    # A loss may hold buffers or a frozen net; the trainer must put it where the method runs. On CPU the move is a
    # no-op, so the test records the call itself.
    from domadapt.losses.cycle import CycleLoss

    moved = []
    original = CycleLoss.to

    def recording_to(self, *args, **kwargs):
        moved.append(args[0] if args else kwargs.get("device"))
        return original(self, *args, **kwargs)
    monkeypatch.setattr(CycleLoss, "to", recording_to)
    from domadapt.api import fit

    fit(parse_recipe(tiny_recipe_data()), tmp_path / "run", show_progress=False, log=lambda _: None)
    # The memory check sizes a step on the meta device before the run; every other move is to the run's device.
    run_moves = [d for d in moved if torch.device(d).type != "meta"]
    assert run_moves and all(torch.device(d).type == "cpu" for d in run_moves)


def test_the_trainer_flushes_subnormals_on_the_cpu_when_told_to(tmp_path):
    # Weights that weight decay shrinks towards zero become subnormal and slow every CPU step (see
    # benchmarks/denormal.py); train.flush_denormal: true computes them as zero.
    tiny = 1e-39  # below float32's smallest normal number, 1.2e-38
    try:
        torch.set_flush_denormal(False)
        Trainer(parse_recipe(tiny_recipe_data()), tmp_path / "off", show_progress=False)  # off by default
        assert torch.tensor([tiny]).item() != 0.0
        data = tiny_recipe_data()
        data["train"]["flush_denormal"] = True
        Trainer(parse_recipe(data), tmp_path / "on", show_progress=False)
        if torch.set_flush_denormal(True):  # the CPU can flush (x86 with SSE3; others leave subnormals alone)
            assert torch.tensor([tiny]).item() == 0.0
    finally:
        torch.set_flush_denormal(False)


# ------------------------------------------------------------------------------------ the held-out criterion


def _records(run_dir: Path) -> tuple[list[dict], list[dict]]:
    """(training records, validation records) of metrics.jsonl."""
    lines = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [r for r in lines if "val_criterion" not in r], [r for r in lines if "val_criterion" in r]


def _held_out_data(**train) -> dict:
    data = tiny_recipe_data()
    data["train"] = {**data["train"], "epochs": 3, "decay_epochs": 1, "val_fraction": 0.25, **train}
    return data


def test_validation_holds_out_the_last_images_and_leaves_training_as_it_was(tmp_path):
    checked, _ = _train(tmp_path, "checked", _held_out_data())
    unchecked, _ = _train(tmp_path, "unchecked", _held_out_data(validate_every=10))  # never validates
    assert checked.steps_per_epoch == 4  # 12 images a domain, the last 3 held out: 9 // batch 2
    a, val = _records(tmp_path / "checked")
    b, none = _records(tmp_path / "unchecked")
    assert none == [] and [v["epoch"] for v in val] == [1, 2, 3] and [v["step"] for v in val] == [4, 8, 12]
    assert a == [{**r, "pairs_per_s": a[i]["pairs_per_s"]} for i, r in enumerate(b)]  # same losses, step by step
    for v in val:  # the criterion is the weighted sum of the non-adversarial terms
        weights = {"cycle": 10.0, "domain": 1.0, "ssim_disc": 0.1, "triplet_divs": 0.1}
        total = sum(weights[k[len("val_"):].rsplit("_", 1)[0]] * x  # val_<loss>_<direction>
                    for k, x in v.items() if k.startswith("val_") and k != "val_criterion")
        assert v["val_criterion"] == pytest.approx(total, rel=1e-6)
        assert not any("adversarial" in k for k in v)
    state = load_checkpoint(tmp_path / "checked" / "checkpoints" / "last.pt")["validation"]
    assert [c[2] for c in state["curve"]] == pytest.approx([v["val_criterion"] for v in val])
    assert state["stopped"] is None


def test_validation_survives_an_interruption_exactly(tmp_path):
    _, full = _train(tmp_path, "full", _held_out_data())
    _train(tmp_path, "part", _held_out_data(), stop_at_step=6)
    _train(tmp_path, "part", _held_out_data(), resume=True)
    expected = _records(full)[1]
    got = _records(tmp_path / "part")[1]
    assert [v["epoch"] for v in got] == [1, 2, 3]
    for e, g in zip(expected, got):
        assert g == pytest.approx(e, rel=1e-6, abs=1e-7)


def test_patience_stops_the_run_and_a_resume_does_not_continue_it(tmp_path, monkeypatch):
    scripted = iter([3.0, 2.0, 2.5, 2.4, 1.0])

    def fake_validate(self, method, losses):
        return {"val_criterion": next(scripted)}

    monkeypatch.setattr(Trainer, "_validate", fake_validate)
    lines: list[str] = []
    trainer, run = _train(tmp_path, "stop", _held_out_data(epochs=5, decay_epochs=1, patience=2), log=lines.append)
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["step"] == 16 and state["finished"]  # epoch 4 of 5: no gain in epochs 3 and 4 over epoch 2
    assert state["validation"]["best_epoch"] == 2 and state["validation"]["stopped"] == 4
    assert any("stopped after epoch 4 of 5" in line and "2 validation(s)" in line for line in lines)
    again: list[str] = []
    _train(tmp_path, "stop", _held_out_data(epochs=5, decay_epochs=1, patience=2), resume=True, log=again.append)
    assert any("nothing left to train" in line for line in again)
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 16


def test_patience_without_a_held_out_share_is_refused():
    from domadapt.errors import RecipeError
    with pytest.raises(RecipeError, match="patience 2 needs a held-out share of the train split; set val_fraction"):
        parse_recipe(_held_out_data(val_fraction=0.0, patience=2))

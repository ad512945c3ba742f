"""The *Context tensors* section: the tensors each method's training-step context produces, each described by its
docstring, with the losses that read it, and the tensors each loss needs with the methods that produce them."""

from __future__ import annotations

import dataclasses
import functools
import inspect
from typing import Any

from ..losses.base import ConstraintLoss
from .docstrings import _markdown, _own_doc, docstring_entries
from .plugins import DISTRIBUTIONS, _plugins
from .tables import _code, _link

CONTEXT_TENSORS = "Context tensors"  # the title of the section on methods' tensors and losses' needs


def tensor_docs(context: type) -> dict[str, str]:
    """The one-line description of each tensor of a method's context class: the first paragraph of its
    ``cached_property``'s docstring, or for a dataclass field (``x_a``, ``x_b``) its entry in the ``Attributes:``
    section of the docstring of the class that declares it; ``""`` where there is none."""
    docs: dict[str, str] = {}
    for klass in reversed(context.__mro__):
        if dataclasses.is_dataclass(klass):
            docs.update(docstring_entries(_own_doc(klass), "Attributes"))
        for name, value in vars(klass).items():
            if isinstance(value, functools.cached_property) and value.__doc__:
                docs[name] = " ".join(inspect.cleandoc(value.__doc__).split("\n\n", 1)[0].split())
    return {name: docs.get(name, "") for name in context.tensor_names()}


def _function(method: Any) -> Any:
    """The function under a bound (class) method."""
    return getattr(method, "__func__", method)


def _default_needs(loss: Any) -> tuple[str, ...]:
    """The tensors a loss class needs with its default options (``needs_for(Config())``, else ``needs``)."""
    needs_for, config = getattr(loss, "needs_for", None), getattr(loss, "Config", None)
    if needs_for is not None:
        try:
            return tuple(needs_for(config() if config is not None else None))
        except TypeError:  # a Config with required fields: no default options to ask about
            pass
    return tuple(getattr(loss, "needs", ()))


def _codes(names: list[str] | tuple[str, ...]) -> str:
    return ", ".join(_code(n) for n in names) if names else "none"


def _context_sections(distributions: tuple[str, ...] = DISTRIBUTIONS, own: str | None = None) -> list[str]:
    """The section on the methods and losses of ``distributions``; with ``own``, only the methods and losses of
    that distribution get rows (those of the others still show as their readers and producers)."""
    method_plugins, loss_plugins = _plugins("methods", distributions), _plugins("losses", distributions)
    methods = [(record.name, obj) for record, obj in method_plugins]
    losses = [(record.name, obj) for record, obj in loss_plugins]
    shown_methods = {record.name for record, _ in method_plugins if own in (None, record.distribution)}
    shown_losses = {record.name for record, _ in loss_plugins if own in (None, record.distribution)}
    produced = {name: set(obj.produces()) for name, obj in methods}
    needs = {name: _default_needs(obj) for name, obj in losses}
    blocks = [f"## {CONTEXT_TENSORS}",
              "A method describes one training step as a *context*: a dataclass of named tensors, each computed the "
              "first time a loss reads it, so a forward pass no loss needs never runs. `Method.produces()` lists "
              "the names; a loss declares the names it `needs`, and a recipe that pairs a loss with a method that "
              "does not produce them is refused when it is loaded, before any training. Each tensor is a batch: "
              "`a` stands for the step's first domain and `b` for its second (domains A and B of a two-domain "
              "recipe; for a method of more domains, the two drawn for the step), and `x_a`, `x_b` are its input "
              "images in [-1, 1]. The descriptions are the docstrings of the contexts' properties; *read by* "
              "lists the losses that read a tensor among those the method can feed (it produces all they need)."]
    for name, obj in methods:
        if name not in shown_methods:
            continue
        context, trainable = obj.Context, getattr(obj, "trainable", True)
        intro = f"`{context.__module__}.{context.__qualname__}`."
        if not trainable:
            intro += f" `{name}` trains nothing, so a recipe with it lists no losses."
        rows = ["| tensor | what it is | read by |", "|---|---|---|"]
        for tensor, text in tensor_docs(context).items():
            # the losses this method can train (it produces all they need) that read this tensor
            readers = [loss for loss, wanted in needs.items()
                       if trainable and tensor in wanted and set(wanted) <= produced[name]]
            text = text[:1].upper() + text[1:]
            rows.append(f"| {_code(tensor)} | {_markdown(text, cell=True)} | {_codes(readers)} |")
        blocks += [f"### Tensors of `{name}`", intro, "\n".join(rows)]
    rows = ["| loss | needs | produced by |", "|---|---|---|"]
    for name, obj in losses:
        if name not in shown_losses:
            continue
        wanted = needs[name]
        providers = [method for method, obj_m in methods
                     if getattr(obj_m, "trainable", True) and set(wanted) <= produced[method]]
        more = _function(getattr(obj, "needs_for", None)) not in (None, _function(ConstraintLoss.needs_for))
        text = _codes(wanted) + (f"; some options add more (its options in {_link('Loss plugins')})" if more else "")
        rows.append(f"| {_code(name)} | {text} | {_codes(providers)} |")
    if own is not None and not shown_losses:
        return blocks
    blocks += ["### What each loss needs",
               "The tensors each loss reads with its default options, and the methods whose contexts produce all "
               "of them (the methods it can train).", "\n".join(rows)]
    return blocks

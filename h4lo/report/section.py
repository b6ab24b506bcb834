"""A report-section plugin's base, what it returns, and how it says that an input is missing."""

from __future__ import annotations

import html
from dataclasses import dataclass
from typing import Any, ClassVar

from h4lo.params import Params
from h4lo.stage import PluginBase


@dataclass
class Section:
    """One part of a report: a title, an HTML fragment, and its place (lower ``order`` first)."""

    title: str
    html: str
    order: int = 100


@dataclass
class NoParams(Params):
    """The parameters of a section that has none."""


class SectionPlugin(PluginBase):
    """Base of the ``h4lo.report_sections`` plugins: a subclass declares ``name``, ``title`` and
    ``order`` (lower first) as class keywords, ``Params`` when it has parameters, and implements
    :meth:`render`."""

    name: ClassVar[str]
    title: ClassVar[str]
    order: ClassVar[int] = 100
    Params: ClassVar[type[Params]] = NoParams

    def render(self, ctx: Any) -> Section | None:
        """This section for the report context ``ctx``, or None when it has nothing to show."""
        raise NotImplementedError

    def section(self, body: str) -> Section:
        """This plugin's section with the HTML fragment ``body``."""
        return Section(self.title, body, order=self.order)


class MissingArtefact(LookupError):
    """An input a section needs is absent; the report shows ``missing: <what>`` instead."""

    def __init__(self, *what: str):
        super().__init__(", ".join(what))
        self.what = what


def missing_section(title: str, what: tuple[str, ...] | list[str], order: int = 100) -> Section:
    """A short note naming the absent inputs (``missing: derived/states/states.json``)."""
    names = ", ".join(f"<code>{html.escape(w)}</code>" for w in what)
    return Section(title, f'<p class="missing">missing: {names}</p>', order)


def error_section(title: str, message: str, order: int = 100) -> Section:
    """A note for a corrupt artefact; ``message`` names it (an ``H4loError`` message)."""
    return Section(title, f'<p class="error">could not read: {html.escape(message)}</p>', order)

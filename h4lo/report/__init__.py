"""The HTML report: off-screen figures and sections from ``h4lo.report_sections`` plugins.

A section plugin subclasses :class:`SectionPlugin` (``name``, ``title``, ``order``, a ``Params``
dataclass when it has parameters) and implements ``render(self, ctx: ReportContext) -> Section |
None`` (see docs/report.md).
"""

from h4lo.report.context import ReportContext
from h4lo.report.section import MissingArtefact, Section, SectionPlugin
from h4lo.states.files import States

__all__ = ["MissingArtefact", "ReportContext", "Section", "SectionPlugin", "States"]

"""The HTML report: off-screen figures and sections from ``h4lo.report_sections`` plugins.

A section plugin is a class with ``name``, ``api_version = 1``, a ``Params`` dataclass and
``render(self, ctx: ReportContext) -> Section | None`` (see docs/report.md).
"""

from h4lo.report.context import ReportContext
from h4lo.report.section import MissingArtefact, Section
from h4lo.states.files import States

__all__ = ["MissingArtefact", "ReportContext", "Section", "States"]

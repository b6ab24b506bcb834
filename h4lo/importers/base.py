"""The base of the importer plugins (group ``h4lo.importers``)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

from h4lo.errors import H4loError
from h4lo.files import folder_lock
from h4lo.session import Session
from h4lo.stage import PluginBase


class SessionImporter(PluginBase):
    """A foreign recording into a new session folder.

    A subclass declares ``name`` and what its source is (``source_kind``: ``"file"``, ``"folder"``
    or ``"file or folder"``; ``source_name``, e.g. ``"CARMEN log"``, for messages) as class
    keywords, sets ``Params`` and implements :meth:`write`. :meth:`import_session` refuses a missing source and returns the
    written session opened again, so its manifest is validated."""

    name: ClassVar[str]
    Params: ClassVar[type]
    source_kind: ClassVar[str] = "file"
    source_name: ClassVar[str] = "recording"

    def import_session(self, source: Path, out: Path, params: Any) -> Session:
        """Create the session ``out`` from ``source`` (refusing an existing non-empty ``out``)."""
        source = Path(source)
        found = {"file": source.is_file, "folder": source.is_dir, "file or folder": source.exists}[self.source_kind]
        if not found():
            raise H4loError(f"{source}: no such {self.source_name} {self.source_kind}")
        out = Path(out)
        made = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        try:
            with folder_lock(out, "session"):  # two imports into one empty folder: the second is refused
                return Session.open(self.write(source, out, params).path)
        except BaseException:
            if made and out.is_dir() and not any(out.iterdir()):
                out.rmdir()  # nothing was written: leave no empty folder behind
            raise

    def write(self, source: Path, out: Path, params: Any) -> Session:
        """Create ``out`` with ``Session.create``, keep the original bytes under ``raw/``
        (``Session.keep_raw``) and write the streams."""
        raise NotImplementedError

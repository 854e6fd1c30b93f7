"""What a model reader is: a name, the file names it claims, a sniff of the first bytes, and ``read``.

A reader turns one file (or one folder) into a :class:`~.common.RawFile` in the file's own CRS; everything
after that (to lon/lat, to the local frame, heights, terrain, merging files) is shared, in :mod:`.loading`.
The readers are listed in :data:`shadowmatch.worker.loaders.registry.READERS`; :func:`detect_format` asks
them in order.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from shadowmatch.core.errors import ModelError

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.common import RawFile
    from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["SNIFF_BYTES", "ModelReader", "detect_format"]

SNIFF_BYTES = 4096
"""How many leading bytes of a file :meth:`ModelReader.sniff` sees."""


class ModelReader:
    """One model format. Subclasses set ``name``, ``suffixes`` and ``description`` and implement :meth:`read`;
    they override :meth:`sniff` (content detection), :meth:`sniff_json` or :meth:`takes_folder` when the
    format can be told by content, by a parsed JSON document or is a folder.

    ``suffixes`` are matched against the end of the lower-cased file name, so ``".city.json"`` works."""

    name: ClassVar[str] = ""
    """The format's name: ``--format NAME`` and the key in the registry."""
    suffixes: ClassVar[tuple[str, ...]] = ()
    """File-name endings (lower case, with the dot) that mean this format."""
    description: ClassVar[str] = ""
    """What the format is, for help texts and error messages, e.g. ``"KML/KMZ"``."""
    folder: ClassVar[str] = ""
    """What folder the reader takes (with :meth:`takes_folder`), for error messages; empty: none."""

    def takes_folder(self, path: Path) -> bool:
        """Whether this reader reads the folder ``path`` (default: no)."""
        return False

    def sniff(self, head: bytes) -> bool:
        """Whether the first :data:`SNIFF_BYTES` bytes of a file of unknown name are this format (default: no).
        Sniffs of different readers should not overlap."""
        return False

    def sniff_json(self, doc: Any) -> bool:
        """Whether a JSON document whose first bytes said nothing (``doc``: the parsed file) is this format."""
        return False

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        """Read ``path`` into a :class:`~.common.RawFile` (coordinates in the file's CRS). Raises
        :class:`~shadowmatch.core.errors.ModelError` naming the file, the feature and the problem."""
        raise NotImplementedError


def detect_format(path: Path, readers: dict[str, ModelReader], formats: str) -> str:
    """The name of the reader of ``path`` among ``readers`` (in their order): a folder a reader takes, else the
    file name's ending, else the first bytes, else (JSON) the parsed document. ``formats``: the valid formats,
    for the error message."""
    if path.is_dir():
        for r in readers.values():
            if r.takes_folder(path):
                return r.name
        kinds = " or ".join(r.folder for r in readers.values() if r.folder) or "a folder any reader takes"
        raise ModelError(f"{path}: is a directory but not {kinds}; pass the model files themselves")
    name = path.name.lower()
    for r in readers.values():
        if name.endswith(r.suffixes):
            return r.name
    try:
        with path.open("rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError as exc:
        raise ModelError(f"{path}: cannot read: {exc}") from None
    for r in readers.values():
        if r.sniff(head):
            return r.name
    if head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"{"):  # JSON the first bytes did not name: parse it
        from shadowmatch.worker.loaders.common import parse_json

        doc = parse_json(path, path.read_bytes())
        for r in readers.values():
            if r.sniff_json(doc):
                return r.name
        t = doc.get("type") if isinstance(doc, dict) else None
        raise ModelError(f"{path}: JSON of type {t!r} that no reader takes (valid: {formats})")
    suf = path.suffix.lower()
    raise ModelError(f"{path}: unknown model format (extension {suf or 'none'}); valid: {formats}")

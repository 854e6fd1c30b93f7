"""Archive URLs as they may be shown: without the secrets a URL can carry.

An archive URL may hold credentials (``https://user:password@host/…``) or be presigned (``?X-Amz-Signature=…``,
``?sig=…``): neither may appear in an error message sent to a client, in a log line or in a start-up error.
:func:`redact_url` is what every message names an archive by; :func:`scrub` cleans a third party's message
(fsspec's, a socket's) that may quote the URL.

::

    >>> redact_url("https://bob:hunter2@tiles.example.org/city.pmtiles?X-Amz-Signature=abc")
    'https://***@tiles.example.org/city.pmtiles?***'
"""

from __future__ import annotations

import re
from urllib.parse import urlsplit

__all__ = ["REDACTED", "redact_url", "scrub"]

REDACTED = "***"
"""What stands in for a secret."""

_URL_RE = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*://[^\s'\"<>]+")


def redact_url(url: str) -> str:
    """``url`` with its userinfo (``user:password@``) and its query string (presigned URLs sign there) replaced
    by ``***``, and no fragment; text that is not a URL is returned as it is."""
    if "://" not in url:
        return url
    scheme, _, rest = url.partition("://")
    authority, slash, path = rest.partition("/")
    if "@" in authority:
        authority = REDACTED + "@" + authority.rsplit("@", 1)[1]
    path = path.split("#", 1)[0]
    if "?" in path:
        path = path.split("?", 1)[0] + "?" + REDACTED
    elif "?" in authority:  # https://host?query, no path
        authority = authority.split("?", 1)[0] + "?" + REDACTED
    return f"{scheme}://{authority}{slash}{path}"


def scrub(text: str, *urls: str) -> str:
    """``text`` with every URL in it redacted (:func:`redact_url`), and also each of ``urls`` and its secret
    parts wherever they appear without their scheme (a library may quote only the host and path)."""
    out = _URL_RE.sub(lambda m: redact_url(m.group(0)), text)
    for url in urls:
        try:
            parts = urlsplit(url)
        except ValueError:
            continue
        secrets = [parts.query, parts.password or "", parts.username or "", parts.fragment]
        for s in sorted((s for s in secrets if len(s) >= 3), key=len, reverse=True):
            out = out.replace(s, REDACTED)
    return out

"""One content hash for every cache and store key: SHA-256 of canonical JSON."""

from __future__ import annotations

import hashlib
import json
from typing import Any


def content_hash(data: Any, digits: int = 16) -> str:
    """Hex digest prefix of ``data`` as sorted, compact JSON (equal content, equal key)."""
    blob = json.dumps(data, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()[:digits]

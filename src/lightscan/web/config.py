"""The studio's settings: where the scans live, where the server listens, its limits."""

from __future__ import annotations

import ipaddress
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from lightscan._core.errors import InputError

__all__ = ["CONFIG_VERSION", "StudioConfig", "is_loopback"]

#: Version of the ``to_dict`` layout.
CONFIG_VERSION = 1


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (``127.0.0.0/8``, ``::1``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class StudioConfig:
    """Settings of a studio server.

    ===================  ======  ==================================================================
    field                unit    meaning
    ===================  ======  ==================================================================
    scans_dir            path    folder of the scan folders; every file the studio reads or writes
                                 is inside it
    host                 --      address to listen on (``127.0.0.1`` by default)
    port                 --      TCP port (0 < port < 65536)
    token                --      access token; required when ``host`` is not a loopback address
    rig_scale            --      resolution scale of the virtual rig (1.0: 1280 x 1024 camera)
    max_request_bytes    bytes   largest request body accepted
    max_upload_bytes     bytes   largest uploaded file accepted (at most ``max_request_bytes``)
    max_points           points  most points the 3-D view is sent (more are decimated evenly)
    calibration_views    views   board poses of a virtual calibration run by default
    ===================  ======  ==================================================================

    Raises
    ------
    InputError
        For a bad value, or a non-loopback ``host`` without a ``token``.
    """

    scans_dir: Path
    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    rig_scale: float = 0.5
    max_request_bytes: int = 64 * 1024 * 1024
    max_upload_bytes: int = 32 * 1024 * 1024
    max_points: int = 4_000_000
    calibration_views: int = 8

    def __post_init__(self) -> None:
        object.__setattr__(self, "scans_dir", Path(self.scans_dir))
        if not isinstance(self.host, str) or not self.host:
            raise InputError(f"host: expected an address such as 127.0.0.1, got {self.host!r}")
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 0 < self.port < 65536:
            raise InputError(f"port: expected an integer 1..65535, got {self.port!r}")
        if self.token is not None and (not isinstance(self.token, str) or len(self.token) < 8):
            raise InputError("token: expected a string of at least 8 characters or None, got a shorter one")
        if not is_loopback(self.host) and self.token is None:
            raise InputError(
                f"token: expected a token to listen on {self.host!r} (only 127.0.0.1 / localhost is open without one), "
                "got none"
            )
        if isinstance(self.rig_scale, bool) or not isinstance(self.rig_scale, (int, float)) or not self.rig_scale > 0:
            raise InputError(f"rig_scale: expected a number > 0, got {self.rig_scale!r}")
        for name in ("max_request_bytes", "max_upload_bytes", "max_points", "calibration_views"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"{name}: expected a positive integer, got {value!r}")
        if self.max_upload_bytes > self.max_request_bytes:
            raise InputError(
                f"max_upload_bytes: expected at most max_request_bytes ({self.max_request_bytes}), "
                f"got {self.max_upload_bytes}"
            )
        if self.calibration_views < 4:
            raise InputError(f"calibration_views: expected at least 4 board poses, got {self.calibration_views}")

    @property
    def needs_token(self) -> bool:
        """Whether requests must carry the token."""
        return self.token is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings (the token is left out)."""
        d = asdict(self)
        d["scans_dir"] = str(self.scans_dir)
        d.pop("token")
        return {"version": CONFIG_VERSION, **d}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, token: str | None = None) -> StudioConfig:
        """Inverse of :meth:`to_dict` (the token is passed apart).

        Raises
        ------
        InputError
            Another version, unknown keys or bad values.
        """
        d = dict(data)
        version = d.pop("version", None)
        if version != CONFIG_VERSION:
            raise InputError(f"version: expected {CONFIG_VERSION}, got {version!r}")
        known = {f for f in cls.__dataclass_fields__ if f != "token"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(f"studio settings: unknown keys {unknown}; expected some of {sorted(known)}")
        return cls(token=token, **d)

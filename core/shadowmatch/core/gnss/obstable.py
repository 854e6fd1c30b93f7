"""Code observations as one numpy table: a row per (epoch, satellite, signal).

What the RINEX observation reader (:mod:`shadowmatch.core.gnss.rinexobs`) and the Android raw-measurement reader
(:mod:`shadowmatch.core.obs.rawgnss`) both produce, and what SPP (:mod:`shadowmatch.core.gnss.spp`) and the epoch
builder (:mod:`shadowmatch.core.gnss.gnssepochs`) read.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64

__all__ = ["ObsTable"]


@dataclass
class ObsTable:
    """Pseudoranges and C/N0 of one or more signals per satellite, one row each.

    ``t_gps_s`` (n_epochs,) epoch times (receive times) [GPS s]; rows: ``epoch`` (n,) int64 index into
    ``t_gps_s``, ``sys`` (n,) '<U1' RINEX system letter, ``prn`` (n,) int64, ``pr_m`` (n,) pseudorange [m]
    (NaN if none), ``cn0_dbhz`` (n,) [dB-Hz] (NaN if none), ``doppler_hz`` (n,) Doppler of the same signal
    [Hz] (NaN if none; positive when the satellite approaches), ``code`` (n,) '<U3' RINEX 3 observation code
    of the signal (e.g. 'C1C', 'C5Q', 'C2I'). ``freq_hz`` (n,) carrier frequency [Hz] where measured (NaN or
    None: from ``code``); ``var_factor`` (n,) a factor on the SPP variance of the row (Android's multipath
    flag; None: 1). ``approx_ecef_m``: an approximate receiver position [m] or None. ``skipped``: what the
    reader skipped, by reason (``bad_line``, ``sat_count_mismatch``, ``state_no_tow``, …), ``n_skipped``
    their total.
    """

    t_gps_s: F64
    epoch: I64
    sys: NDArray[np.str_]
    prn: I64
    pr_m: F64
    cn0_dbhz: F64
    code: NDArray[np.str_]
    approx_ecef_m: F64 | None = None
    doppler_hz: F64 | None = None
    version: float = 3.0
    source: str = ""
    n_skipped: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    """Skipped lines or epoch records by reason (``n_skipped`` is their sum)."""
    freq_hz: F64 | None = None
    var_factor: F64 | None = None

    @property
    def n_epochs(self) -> int:
        return int(self.t_gps_s.size)

    def epoch_slices(self) -> list[slice]:
        """Row ranges of each epoch (rows are sorted by epoch)."""
        b = np.searchsorted(self.epoch, np.arange(self.n_epochs + 1))
        return [slice(int(b[i]), int(b[i + 1])) for i in range(self.n_epochs)]

"""Independent reference solutions for validation: analytic series and published data.

The data files live in ``fpm_core/reference_data/``; their README.md gives formulas, sources
and normalisations. Everything here is independent of the solver.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import NamedTuple

import numpy as np

CAVITY_PROFILES = ("u_vertical_centreline", "v_horizontal_centreline")
_GHIA_PROFILES = {"u_vertical_centreline": "u_vs_y", "v_horizontal_centreline": "v_vs_x"}
_TABLE1_DATASET = "LiuXieLiu2005_Table1"
_TABLE1_COLUMNS = {
    "HT_exp": "HT_exp",
    "HT_m": "HT_Monaghan",
    "HT_p": "HT_FPM",
    "SR_exp": "SR_exp",
    "SR_m": "SR_Monaghan",
    "SR_p": "SR_FPM",
}
# Modes whose decay factor exp(-k² π² ν t / L²) is below this are dropped (they cannot matter).
_NEGLIGIBLE_DECAY = 1e-20
_MODE_BLOCK = 512  # modes evaluated at once, bounding memory to points x block


def poiseuille_series(
    y: np.ndarray | float,
    t: np.ndarray | float,
    *,
    force: float,
    nu: float,
    width: float,
    terms: int = 100_000,
) -> np.ndarray:
    """Start-up plane Poiseuille flow: Morris, Fox & Zhu (1997), J. Comput. Phys. 136:214-226.

    Plates at y = 0 and y = ``width``, fluid at rest at t = 0, body force ``force`` (m/s²)
    along x from t = 0::

        u(y, t) = F/(2ν) y (L − y)
                  − Σ_{n≥0} 4 F L² / (ν π³ (2n+1)³) sin((2n+1) π y / L) exp(−(2n+1)² π² ν t / L²)

    ``y`` (0 <= y <= L) and ``t`` (>= 0) broadcast against each other. At t = 0 the initial
    state, 0, is returned exactly (there the series converges only like n⁻²). For t > 0 every
    mode with decay factor above 1e-20 is summed, up to ``terms`` modes: converged to rounding
    for t > 5e-10 L²/ν (the default ``terms``), and only a few modes at the paper's scales
    (L = 1 mm, ν = 1e-6 m²/s, t ≳ 1 ms).
    """
    y_arr, t_arr = _checked_points(y, t, width)
    modes = np.arange(1, 2 * terms, 2, dtype=np.float64)
    amplitudes = -4.0 * force * width**2 / (nu * math.pi**3 * modes**3)
    steady = force / (2.0 * nu) * y_arr * (width - y_arr)
    u = steady + _decaying_sines(y_arr, t_arr, modes, amplitudes, nu=nu, width=width)
    return np.where(t_arr == 0.0, 0.0, u)


def couette_series(
    y: np.ndarray | float,
    t: np.ndarray | float,
    *,
    wall_speed: float,
    nu: float,
    width: float,
    terms: int = 100_000,
) -> np.ndarray:
    """Start-up plane Couette flow: Morris, Fox & Zhu (1997), J. Comput. Phys. 136:214-226.

    Lower plate (y = 0) fixed, upper plate (y = ``width``) moving at ``wall_speed`` along x
    from t = 0, fluid at rest before::

        u(y, t) = V0 y / L + Σ_{n≥1} 2 V0 / (n π) (−1)ⁿ sin(n π y / L) exp(−ν n² π² t / L²)

    At t = 0 the initial state is returned exactly (0 inside, V0 on the moving plate); for
    t > 0 modes are summed as in :func:`poiseuille_series` (converged for t > 5e-10 L²/ν).
    """
    y_arr, t_arr = _checked_points(y, t, width)
    modes = np.arange(1, terms + 1, dtype=np.float64)
    amplitudes = 2.0 * wall_speed / (modes * math.pi) * np.where(modes % 2 == 0, 1.0, -1.0)
    u = wall_speed * y_arr / width + _decaying_sines(y_arr, t_arr, modes, amplitudes, nu=nu, width=width)
    initial = np.where(y_arr == width, wall_speed, 0.0)
    return np.where(t_arr == 0.0, initial, u)


def cavity_reference(re: float, profile: str) -> tuple[np.ndarray, np.ndarray]:
    """Converged lid-driven cavity centreline profile from ``cavity_fd_reference.csv``.

    Second-order stream-function/vorticity finite differences on grids up to 1025²
    (error ≤ 2.3e-6 at Re 1, ≤ 1.5e-5 at Re 100, in lid speeds; see reference_data/README.md).
    ``profile`` is ``"u_vertical_centreline"`` (u(x = 0.5, y) against y) or
    ``"v_horizontal_centreline"`` (v(x, y = 0.5) against x). Returns (coord, value), sorted by
    coord, normalised by side length and lid speed.
    """
    _check_profile(profile)
    return _profile("cavity_fd_reference.csv", re, profile)


def ghia_reference(re: float, profile: str) -> tuple[np.ndarray, np.ndarray]:
    """Ghia, Ghia & Shin (1982), J. Comput. Phys. 48:387, Tables I-II (Re 100, 400, 1000).

    Same ``profile`` names and return value as :func:`cavity_reference`. Ghia's 129² grid
    differs from the converged solution by up to 0.005 (u) and 0.009 (v) at Re 100, so
    prefer :func:`cavity_reference` there.
    """
    _check_profile(profile)
    return _profile("ghia1982_cavity.csv", re, _GHIA_PROFILES[profile])


@dataclass(frozen=True)
class DamBreakSeries:
    """One (dataset, quantity) series of ``dam_break_reference.csv``.

    ``t_norm_def`` and ``value_norm_def`` state the normalisation, which differs between
    datasets: Martin & Moyce use T = t √(2g/a) (a the column width), Liu, Xie & Liu's Table 1
    t* = t √(g/H0); for a square column T = √2 t*. ``t_raw_s`` is NaN where the file has none.
    """

    dataset: str
    quantity: str
    t_norm: np.ndarray
    value: np.ndarray
    t_raw_s: np.ndarray
    t_norm_def: str
    value_norm_def: str
    column_geometry: str
    kind: str
    source: str


class DamBreakTable1(NamedTuple):
    """Table 1 of Liu, Xie & Liu (2005), Appl. Math. Model. 29:1252, dam break, square column.

    ``times`` is t* = t √(g/H0). HT: water column height / H0; SR: surge front / initial
    width. ``_exp`` experiment (Martin & Moyce), ``_m`` Monaghan's SPH (1994), ``_p`` the
    paper's FPM.
    """

    times: np.ndarray
    HT_exp: np.ndarray
    HT_m: np.ndarray
    HT_p: np.ndarray
    SR_exp: np.ndarray
    SR_m: np.ndarray
    SR_p: np.ndarray


def dam_break_reference() -> dict[tuple[str, str], DamBreakSeries]:
    """All series of ``dam_break_reference.csv``, keyed by (dataset, quantity).

    Datasets: ``LiuXieLiu2005_Table1`` (see :func:`dam_break_table1`), Martin & Moyce (1952)
    front data ``MM1952_*`` (two digitisations and a third source), Koshizuka & Oka (1996)
    ``KO1996_*``, and the undocumented ``*_unattributed_*`` series; provenance per row is in
    the ``source`` field. Digitisations of one experiment differ by 5-10 % in time.
    """
    grouped: dict[tuple[str, str], list[dict[str, str]]] = {}
    for row in _rows("dam_break_reference.csv"):
        grouped.setdefault((row["dataset"], row["quantity"]), []).append(row)
    return {key: _dam_break_series(rows) for key, rows in grouped.items()}


def dam_break_table1() -> DamBreakTable1:
    """Table 1 of Liu, Xie & Liu (2005) from the ``LiuXieLiu2005_Table1`` rows."""
    series = dam_break_reference()
    columns = {field: series[_TABLE1_DATASET, quantity] for field, quantity in _TABLE1_COLUMNS.items()}
    times = columns["HT_exp"].t_norm
    for field, column in columns.items():
        if not np.array_equal(column.t_norm, times):
            raise ValueError(f"{_TABLE1_DATASET}: {field} is not given at the times {times.tolist()}")
    return DamBreakTable1(times, **{field: column.value for field, column in columns.items()})


def _checked_points(y: np.ndarray | float, t: np.ndarray | float, width: float) -> tuple[np.ndarray, np.ndarray]:
    y_arr, t_arr = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(t, dtype=np.float64))
    if np.any(t_arr < 0.0):
        raise ValueError("t must be >= 0")
    if np.any((y_arr < 0.0) | (y_arr > width)):
        raise ValueError(f"y must lie between the plates, 0 <= y <= {width}")
    return y_arr, t_arr


def _decaying_sines(
    y: np.ndarray, t: np.ndarray, modes: np.ndarray, amplitudes: np.ndarray, *, nu: float, width: float
) -> np.ndarray:
    """Σ_k a_k sin(k π y / L) exp(−k² π² ν t / L²) over the modes that matter at t > 0."""
    rate = math.pi**2 * nu / width**2
    positive = t[t > 0.0]
    if positive.size == 0:
        return np.zeros_like(y)
    k_max = math.sqrt(-math.log(_NEGLIGIBLE_DECAY) / (rate * positive.min()))
    used = modes <= k_max
    modes, amplitudes = modes[used], amplitudes[used]

    flat_y, flat_t = y.ravel(), t.ravel()
    total = np.zeros(flat_y.shape)
    for start in range(0, len(modes), _MODE_BLOCK):
        k = modes[start : start + _MODE_BLOCK]
        a = amplitudes[start : start + _MODE_BLOCK]
        sines = np.sin(np.outer(flat_y, k) * (math.pi / width))
        decay = np.exp(-np.outer(flat_t, k**2) * rate)
        total += (sines * decay) @ a
    return total.reshape(y.shape)


def _check_profile(profile: str) -> None:
    if profile not in CAVITY_PROFILES:
        raise ValueError(f"unknown cavity profile {profile!r}; choose from {list(CAVITY_PROFILES)}")


def _profile(filename: str, re: float, profile: str) -> tuple[np.ndarray, np.ndarray]:
    rows = [row for row in _rows(filename) if row["profile"] == profile]
    selected = [row for row in rows if float(row["re"]) == re]
    if not selected:
        available = sorted({float(row["re"]) for row in rows})
        raise ValueError(f"{filename} has no Re = {re}; available: {available}")
    coord = np.array([float(row["coord"]) for row in selected])
    value = np.array([float(row["value"]) for row in selected])
    order = np.argsort(coord, kind="stable")
    return coord[order], value[order]


def _dam_break_series(rows: list[dict[str, str]]) -> DamBreakSeries:
    first = rows[0]
    return DamBreakSeries(
        dataset=first["dataset"],
        quantity=first["quantity"],
        t_norm=np.array([float(row["t_norm"]) for row in rows]),
        value=np.array([float(row["value"]) for row in rows]),
        t_raw_s=np.array([float(row["t_raw_s"]) if row["t_raw_s"] else math.nan for row in rows]),
        t_norm_def=first["t_norm_def"],
        value_norm_def=first["value_norm_def"],
        column_geometry=first["column_geometry"],
        kind=first["kind"],
        source=first["source"],
    )


@cache
def _rows(filename: str) -> tuple[dict[str, str], ...]:
    """Rows of a reference CSV (``#`` lines are comments), read from the installed package."""
    text = resources.files("fpm_core").joinpath("reference_data").joinpath(filename).read_text(encoding="utf-8")
    body = io.StringIO("".join(line for line in text.splitlines(keepends=True) if not line.startswith("#")))
    return tuple(csv.DictReader(body))


def taylor_green_velocity(x: np.ndarray, t: float, re: float, speed: float = 1.0, length: float = 1.0) -> np.ndarray:
    """Taylor–Green vortex on the periodic square of side L: velocity (N, 2) m/s at positions x (N, 2) m.

    u = −U e^{bt} cos(2πx/L) sin(2πy/L), v = U e^{bt} sin(2πx/L) cos(2πy/L), b = −8π²/Re
    (Re = U L/ν; an exact solution of the incompressible Navier–Stokes equations).
    """
    k = 2.0 * math.pi / length
    decay = speed * taylor_green_decay(t, re, speed, length)
    px, py = k * x[:, 0], k * x[:, 1]
    return decay * np.column_stack([-np.cos(px) * np.sin(py), np.sin(px) * np.cos(py)])


def taylor_green_decay(t: float, re: float, speed: float = 1.0, length: float = 1.0) -> float:
    """max |v| / U of the Taylor–Green vortex: exp(−8π² ν t / L²) = exp(−8π² t U/(L Re))."""
    return math.exp(-8.0 * math.pi**2 * t * speed / (length * re))


class DropAxes(NamedTuple):
    t: np.ndarray  # s
    a: np.ndarray  # semi-axis along x, m
    b: np.ndarray  # semi-axis along y, m
    rate: np.ndarray  # A = ȧ/a = −ḃ/b, 1/s


def _drop_rhs(state: np.ndarray) -> np.ndarray:
    """Monaghan (1994) drop: u = A x, v = −A y, p = P0(1 − x²/a² − y²/b²) in the Euler equations give
    Ȧ = A² (b² − a²)/(a² + b²), ȧ = A a, ḃ = −A b."""
    a, b, rate = state
    return np.array([rate * a, -rate * b, rate**2 * (b * b - a * a) / (a * a + b * b)])


def elliptical_drop_axes(t_end: float, initial_rate: float = -100.0, radius: float = 1.0,
                         steps: int = 20_000) -> DropAxes:
    """Semi-axes of the inviscid elliptical drop (Monaghan 1994), classical RK4 from a disc of ``radius``.

    Initial velocity (A x, −A y) with A = ``initial_rate`` (−100/s: v = (−100x, 100y)). The
    flow keeps a b = R² (incompressible) and A² (a² + b²) (kinetic energy: p = 0 on the surface).
    """
    dt = t_end / steps
    out = np.empty((steps + 1, 3))
    out[0] = (radius, radius, initial_rate)
    for n in range(steps):
        s = out[n]
        k1 = _drop_rhs(s)
        k2 = _drop_rhs(s + 0.5 * dt * k1)
        k3 = _drop_rhs(s + 0.5 * dt * k2)
        k4 = _drop_rhs(s + dt * k3)
        out[n + 1] = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return DropAxes(np.linspace(0.0, t_end, steps + 1), out[:, 0], out[:, 1], out[:, 2])


def elliptical_drop_pressure(rho0: float, initial_rate: float = -100.0, radius: float = 1.0) -> str:
    """The drop's initial pressure p = ρ0 A²/2 (1 − r²/R²) as an expression of x, y (from Ȧ = 0 at a = b)."""
    return f"{0.5 * rho0 * initial_rate**2:.17g}*(1 - (x**2 + y**2)/{radius**2:.17g})"

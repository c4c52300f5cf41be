"""``docs/detailed_plant.md`` and ``docs/figures/detailed_plant_*.png``, from the code.

Fills the shipped template ``detailed_plant.md`` (``${name}`` placeholders, every one required)
with numbers computed here from ``DetailedPlantConfig()``: the parameter table (values and
the sources in the field docstrings), derived figures, the performance runs, the identified
lag, the measured cost against the lag plant and the paper's runs with the CACC on the
detailed plant. About two minutes on two cores: ``cacc-mpc docs detailed_plant``.

Not run through :func:`cacc_mpc.studies.sweep`: the figures need whole results (time series
of pedals and gears, the lag plant beside the detailed one) and the cost section times the
runs itself, which a sweep's cache and pool would falsify.
"""

from __future__ import annotations

import ast
import platform
import re
import time
import timeit
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import metrics, scenarios
from ..constants import GRAVITY_MPS2, kmh_to_mps
from ..plants import DetailedPlantConfig, LagPlantConfig, identify_lag, step_response
from ..plants import detailed as detailed_module
from ..plants.detailed import desired_gears, full_load_force_n
from ..plants.identification import LagFit, StepResponse, simulate_lag
from ..simulation import simulate
from .markdown import fill, markdown_rows, read_template, write_text

NAME = "detailed_plant.md"
CFG = DetailedPlantConfig()
DT = 0.01
CONFIGS = {"lag": LagPlantConfig(), "detailed": CFG}


def _quiet(message: str) -> None:
    """A progress sink that prints nothing."""


def plant_stepper(plant: str, n_vehicles: int = 7) -> Callable[[], None]:
    """A bank of ``n_vehicles`` at 100 km/h and a step function under an oscillating command."""
    v = np.full(n_vehicles, 27.8)
    a = np.zeros(n_vehicles)
    bank = type(CONFIGS[plant]).build_bank([CONFIGS[plant]] * n_vehicles, 0.01, v, a)
    x, mu = np.zeros(n_vehicles), np.full(n_vehicles, 0.8)
    phase = np.linspace(0.0, 1.0, n_vehicles)
    state = {"k": 0}

    def step() -> None:
        k = state["k"] = state["k"] + 1
        bank.step(x, v, a, np.sin(2 * np.pi * (k * 0.01 / 20.0 + phase)), mu)

    return step


def cost_ratio(duration_s: float = 300.0, rounds: int = 3) -> float:
    """Best wall time of the ACC oscillation on the detailed plant over the best on the lag
    plant, the runs alternated so that load on the machine hits both alike."""
    best = {"lag": np.inf, "detailed": np.inf}
    for _ in range(rounds):
        for plant in best:
            sc = scenarios.paper_oscillation(controller="acc", plant=plant, duration_s=duration_s)
            t0 = time.perf_counter()
            simulate(sc)
            best[plant] = min(best[plant], time.perf_counter() - t0)
    return best["detailed"] / best["lag"]


def fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


# ----------------------------------------------------------------------------- parameters
def field_docstrings() -> dict[str, str]:
    """The docstring under each field of DetailedPlantConfig, read from the source."""
    tree = ast.parse(Path(detailed_module.__file__).read_text(encoding="utf-8"))
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "DetailedPlantConfig")
    docs: dict[str, str] = {}
    for node, nxt in zip(cls.body, cls.body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
                text = " ".join(nxt.value.value.split())
                text = re.sub(r":\w+:`~?(?:[\w.]+\.)?([^`]+)`", r"`\1`", text)  # Sphinx roles
                docs[node.target.id] = text.replace("``", "`")
    return docs


def parameter_table() -> str:
    rows = []
    for name, doc in field_docstrings().items():
        value = getattr(CFG, name)
        shown = ", ".join(f"{x:g}" for x in value) if isinstance(value, tuple) else f"{value:g}"
        rows.append([f"`{name}`", shown, doc.replace("|", "/")])
    return markdown_rows(["field", "default", "meaning and source"], rows)


def gear_table() -> str:
    rows = []
    speed = np.array([kmh_to_mps(100.0)])
    for g in range(1, CFG.n_gears + 1):
        overall = CFG.gear_ratios[g - 1] * CFG.final_drive_ratio
        m_eq = CFG.mass_kg + 4 * CFG.wheel_inertia_kgm2 / CFG.wheel_radius_m**2
        m_eq += CFG.engine_inertia_kgm2 * overall**2 / CFG.wheel_radius_m**2
        rpm_100 = CFG.engine_rpm_per_mps(g) * speed[0]
        top = CFG.redline_rpm / CFG.engine_rpm_per_mps(g)
        peak = full_load_force_n(CFG, np.array([4250.0 / CFG.engine_rpm_per_mps(g)]))[g - 1, 0]
        rows.append([g, CFG.gear_ratios[g - 1], f"{overall:.2f}", f"{m_eq:.0f}", f"{rpm_100:.0f}", f"{top * 3.6:.0f}",
                     f"{peak:.0f}"])  # fmt: skip
    return markdown_rows(
        ["gear", "i_g", "i_g·i_f", "m_eq [kg]", "rpm at 100 km/h", "km/h at red line", "peak wheel force [N]"], rows
    )


# ----------------------------------------------------------------------------- performance
def bank(speed: float, config: DetailedPlantConfig = CFG):
    v, a = np.array([speed]), np.zeros(1)
    return type(config).build_bank([config], DT, v, a), np.zeros(1), v, a


def coast_down() -> tuple[float, float]:
    """Simulated and hand-worked deceleration when passing 100 km/h with both pedals up."""
    b, x, v, a = bank(kmh_to_mps(105.0))
    zero, mu = np.zeros(1), np.full(1, 0.8)
    while v[0] > kmh_to_mps(100.0):
        gear = b.step_pedals(x, v, a, zero, zero, mu)[2]
    g, c = int(gear[0]), CFG
    n = CFG.engine_rpm_per_mps(g) * v[0]
    overall = c.gear_ratios[g - 1] * c.final_drive_ratio
    force = 0.5 * c.air_density_kgpm3 * c.drag_coefficient * c.frontal_area_m2 * v[0] ** 2
    force += c.rolling_resistance * c.mass_kg * GRAVITY_MPS2
    force += (
        np.interp(n, c.engine_speed_table_rpm, c.drag_torque_nm) * overall / (c.driveline_efficiency * c.wheel_radius_m)
    )
    m_eq = (
        c.mass_kg
        + 4 * c.wheel_inertia_kgm2 / c.wheel_radius_m**2
        + c.engine_inertia_kgm2 * overall**2 / c.wheel_radius_m**2
    )
    return float(-a[0]), float(force / m_eq)


def full_throttle() -> tuple[float, list[tuple[int, float, float]]]:
    b, x, v, a = bank(0.0)
    t, last, shifts = 0.0, 1.0, []
    while v[0] < kmh_to_mps(100.0):
        gear = b.step_pedals(x, v, a, np.ones(1), np.zeros(1), np.full(1, 0.8))[2]
        t += DT
        if gear[0] != last:
            shifts.append((int(last), float(v[0]), float(CFG.engine_rpm_per_mps(int(last)) * v[0])))
            last = gear[0]
    return t, shifts


TOP_GEAR_LIMIT_S = 120.0
"""How long :func:`all_upshifts` drives at full throttle at most [s]: the car is within 1 km/h
of its top speed after about a minute."""


def all_upshifts() -> list[tuple[int, float, float]]:
    """Every full-throttle upshift (gear, speed [m/s], engine speed [rpm]) from standstill
    until the top gear or :data:`TOP_GEAR_LIMIT_S` (:func:`full_throttle` stops at 100 km/h,
    after two of them). The car reaches its top speed in 5th gear (6th has less force than
    the resistance needs there), so four upshifts, no 5→6."""
    b, x, v, a = bank(0.0)
    t, last, shifts = 0.0, 1.0, []
    while last < CFG.n_gears and t < TOP_GEAR_LIMIT_S:
        gear = b.step_pedals(x, v, a, np.ones(1), np.zeros(1), np.full(1, 0.8))[2]
        t += DT
        if gear[0] != last:
            if gear[0] > last:
                shifts.append((int(last), float(v[0]), float(CFG.engine_rpm_per_mps(int(last)) * v[0])))
            last = gear[0]
    return shifts


def braking(mu: float) -> tuple[float, float]:
    b, x, v, a = bank(kmh_to_mps(100.0))
    t = 0.0
    while v[0] > 0.0:
        b.step(x, v, a, np.full(1, -10.0), np.full(1, mu))
        t += DT
    return kmh_to_mps(100.0) / t, float(x[0])


def schedule_table() -> str:
    """Up- and downshift speeds of the map at three load demands λ (a_des-free: F = λ F_env)."""
    speed = np.arange(0.0, 70.0, 0.01)
    rows = []
    for lam in (0.0, 0.3, 0.6, 1.0):
        force = full_load_force_n(CFG, speed)
        n_rpm = np.array([CFG.engine_rpm_per_mps(g) for g in range(1, 7)])[:, None] * speed
        env = np.max(np.where(n_rpm <= CFG.upshift_max_rpm, force, 0.0), axis=0)
        up, down = desired_gears(CFG, speed, lam * env)
        cells = []
        for g in range(1, CFG.n_gears):
            ups = speed[up > g]
            downs = speed[down <= g]
            up_at = f"{ups[0] * 3.6:.0f}" if ups.size else "–"
            down_at = f"{downs[-1] * 3.6:.0f}" if downs.size else "–"
            cells.append(f"{up_at} / {down_at}")
        rows.append([f"{lam:g}", *cells])
    return markdown_rows(["λ", *(f"{g}↔{g + 1} [km/h]" for g in range(1, CFG.n_gears))], rows)


# ----------------------------------------------------------------------------- identification
def identification(figures: Path) -> dict[str, str]:
    r = step_response(CFG)
    pure = identify_lag(r.time_s, r.accel_cmd_mps2, r.accel_mps2)
    dead = identify_lag(r.time_s, r.accel_cmd_mps2, r.accel_mps2, fit_dead_time=True)
    after = r.time_s >= 0.0
    t63 = r.time_s[after][np.argmax(r.accel_mps2[after] >= 0.632)]
    rows = []
    for kmh in (50.0, 80.0, 100.0, 130.0):
        for step in (0.5, 1.0, -1.0, -3.0):
            s = step_response(CFG, speed_mps=kmh_to_mps(kmh), step_mps2=step, duration_s=3.0)
            p = identify_lag(s.time_s, s.accel_cmd_mps2, s.accel_mps2)
            d = identify_lag(s.time_s, s.accel_cmd_mps2, s.accel_mps2, fit_dead_time=True)
            gears = s.signals["gear"][:-1]
            rows.append([f"{kmh:g}", f"{step:+g}", f"{p.lag_s:.3f}", f"{d.lag_s:.3f}", f"{d.dead_time_s:.3f}",
                         f"{d.rms_error_mps2:.3f}", f"{gears[0]:.0f} → {gears[-1]:.0f}"])  # fmt: skip
    step_figure(r, pure, dead, figures)
    return {
        "lag_s": f"{pure.lag_s:.3f}",
        "lag_rms": f"{pure.rms_error_mps2:.3f}",
        "lag_dead_tau": f"{dead.lag_s:.3f}",
        "lag_dead_theta": f"{dead.dead_time_s:.3f}",
        "lag_dead_rms": f"{dead.rms_error_mps2:.3f}",
        "t63": f"{t63:.2f}",
        "default_lag_s": f"{CFG.lag_s:g}",
        "lag_table": markdown_rows(
            ["km/h", "a_des step [m/s²]", "τ (pure) [s]", "τ [s]", "θ [s]", "RMS [m/s²]", "gear"], rows
        ),
    }


def step_figure(r: StepResponse, pure: LagFit, dead: LagFit, figures: Path) -> None:
    import matplotlib.pyplot as plt

    down = step_response(CFG, step_mps2=-1.0)
    fig, axes = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    for col, (s, title) in enumerate(((r, "+1 m/s² at 80 km/h"), (down, "−1 m/s² at 80 km/h"))):
        ax = axes[0, col]
        ax.plot(s.time_s, s.accel_cmd_mps2, "k--", lw=1, label="a_des")
        ax.plot(s.time_s, s.accel_mps2, lw=2, label="a (detailed plant)")
        if col == 0:  # line styles as well as colours: the fits read apart in grayscale
            ax.plot(s.time_s, simulate_lag(s.time_s, s.accel_cmd_mps2, pure.lag_s), ls="-.", lw=1.5,
                    label=f"lag τ = {pure.lag_s:.3f} s")  # fmt: skip
            fit = simulate_lag(s.time_s, s.accel_cmd_mps2, dead.lag_s, dead.dead_time_s)
            ax.plot(s.time_s, fit, ls=":", lw=2, label=f"lag {dead.lag_s:.3f} s + dead time {dead.dead_time_s:.3f} s")
        ax.set_title(title)
        ax.set_ylabel("acceleration [m/s²]")
        ax.legend(fontsize=8)
        axes[1, col].plot(s.time_s, s.signals["gas_pedal"], label="gas")
        axes[1, col].plot(s.time_s, s.signals["brake_pedal"], ls="--", label="brake")
        axes[1, col].set_ylabel("pedal [-]")
        axes[1, col].legend(fontsize=8)
        axes[2, col].step(s.time_s, s.signals["gear"], where="post")
        axes[2, col].set_ylabel("gear")
        axes[2, col].set_ylim(0.5, 6.5)
        axes[2, col].set_xlabel("time from the step [s]")
    for ax in axes.ravel():
        ax.set_xlim(-0.5, 3.0)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(figures / "detailed_plant_step_response.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


GEAR_STYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (8, 2)), (0, (1, 1)), (0, (3, 1, 1, 1, 1, 1)))
"""Line style of each gear's curve (with its colour): the gears read apart in grayscale."""


def traction_figure(shifts: list[tuple[int, float, float]], figures: Path) -> None:
    import matplotlib.pyplot as plt

    speed = np.linspace(0.1, 60.0, 600)
    force = full_load_force_n(CFG, speed)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for g in range(CFG.n_gears):
        ok = CFG.engine_rpm_per_mps(g + 1) * speed <= CFG.redline_rpm
        ax.plot(speed[ok] * 3.6, force[g, ok], ls=GEAR_STYLES[g % len(GEAR_STYLES)], label=f"gear {g + 1}")
    c = CFG
    resist = 0.5 * c.air_density_kgpm3 * c.drag_coefficient * c.frontal_area_m2 * speed**2
    resist += c.rolling_resistance * c.mass_kg * GRAVITY_MPS2
    ax.plot(speed * 3.6, resist, "k-", lw=2.5, marker="o", ms=4, markevery=0.08, label="drag + rolling resistance")
    top = ax.get_xaxis_transform()  # x in data, y in axes: the names sit above the panel
    for g, v, _ in shifts:
        ax.axvline(v * 3.6, color="grey", lw=0.8, ls=":")
        ax.text(v * 3.6, 1.01, f"{g}→{g + 1}", transform=top, ha="center", va="bottom", fontsize=7, color="0.3")
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("full-load wheel force [N]")
    top_gear = shifts[-1][0] + 1 if shifts else 1
    tail = "" if top_gear == CFG.n_gears else f" (top speed in gear {top_gear}: no {top_gear}→{top_gear + 1})"
    ax.set_title(
        "Full-load tractive force per gear (locked converter); dotted: every full-throttle\n"
        f"upshift from standstill to top speed{tail}",
        pad=14,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(figures / "detailed_plant_traction.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


# ----------------------------------------------------------------------------- cost
def cost() -> dict[str, str]:
    per_step = {}
    for plant in ("lag", "detailed"):
        step = plant_stepper(plant)
        per_step[plant] = min(timeit.repeat(step, number=2000, repeat=5)) / 2000 * 1e6
    ratio = cost_ratio(300.0, rounds=3)
    return {
        "step_cost_lag_us": f"{per_step['lag']:.1f}",
        "step_cost_detailed_us": f"{per_step['detailed']:.1f}",
        "cost_ratio": f"{ratio:.2f}",
        "machine": f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"NumPy {np.__version__}",
    }


# ----------------------------------------------------------------------------- the paper's runs
PAPER_RUNS = (
    ("braking, μ = 0.8", lambda plant: scenarios.paper_braking(mu=0.8, controller="cacc", plant=plant), (140, 200)),
    ("braking, μ = 0.5", lambda plant: scenarios.paper_braking(mu=0.5, controller="cacc", plant=plant), (140, 200)),
    ("oscillation, T = 40 s", lambda p: scenarios.paper_oscillation(40.0, controller="cacc", plant=p), (120, 300)),
    ("oscillation, T = 20 s", lambda p: scenarios.paper_oscillation(20.0, controller="cacc", plant=p), (120, 300)),
)


def paper_runs(figures: Path, log: Callable[[str], None] = _quiet) -> str:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 4, figsize=(16, 8), sharex="col")
    rows = []
    for col, (name, make, window) in enumerate(PAPER_RUNS):
        log(f"paper run: {name}")
        results = {plant: simulate(make(plant)) for plant in ("lag", "detailed")}
        res = results["detailed"]
        last = res.n_vehicles - 1
        t = res.time_s
        ax = axes[0, col]
        ax.plot(t, res.accel_cmd_mps2[last], "k--", lw=0.8, label="a_des")
        ax.plot(t, res.accel_mps2[last], lw=1.5, label="a (detailed)")
        ax.plot(t, results["lag"].accel_mps2[last], ls="-.", lw=1, label="a (lag plant)")
        ax.set_title(f"{name}: car {last}")
        ax.legend(fontsize=7)
        axes[1, col].plot(t, res["gas_pedal"][last], label="gas")
        axes[1, col].plot(t, res["brake_pedal"][last], ls="--", label="brake")
        axes[1, col].legend(fontsize=7)
        axes[2, col].step(t, res["gear"][last], where="post")
        axes[2, col].set_ylim(0.5, 6.5)
        axes[2, col].set_xlabel("time [s]")
        for ax in axes[:, col]:
            ax.set_xlim(*window)
            ax.grid(alpha=0.3)
        metric_window = (130.0, 210.0) if "oscillation" in name else None
        for plant, result in results.items():
            s = metrics.summarize(result, window_s=metric_window).iloc[last]
            gas, brake = result.plant_signals.get("gas_pedal"), result.plant_signals.get("brake_pedal")
            pedals = "–"
            if gas is not None and brake is not None:
                pedals = f"{np.nanmax(gas[last]):.2f} / {np.nanmax(brake[last]):.2f}"
            rows.append([name, plant, f"{s['rms_accel_mps2']:.3f}", f"{s['max_decel_mps2']:.2f}",
                         f"{metrics.summarize(result).min_gap_m.iloc[1:].min():.2f}",
                         "yes" if result.collided else "no",
                         pedals])  # fmt: skip
    axes[0, 0].set_ylabel("acceleration [m/s²]")
    axes[1, 0].set_ylabel("pedal [-]")
    axes[2, 0].set_ylabel("gear")
    fig.tight_layout()
    fig.savefig(figures / "detailed_plant_paper_runs.png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return markdown_rows(
        ["run (CACC, h = 0.6 s)", "plant", "RMS a, last car [m/s²]", "max decel, last car [m/s²]",
         "min gap, any follower [m]", "collision", "max gas / brake, last car"],
        rows,
    )  # fmt: skip


def write(out_dir: Path, progress: Callable[[str], None] | None = None) -> Path:
    """Write ``out_dir/detailed_plant.md`` and its three figures in ``out_dir/figures``."""
    log = progress or _quiet
    figures = Path(out_dir) / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    values: dict[str, str] = {"mass_kg": f"{CFG.mass_kg:g}"}
    values["param_table"] = parameter_table()
    values["gear_table"] = gear_table()
    log("performance")
    sim, hand = coast_down()
    values["coast_sim"], values["coast_hand"] = f"{sim:.3f}", f"{hand:.3f}"
    t100, shifts = full_throttle()
    values["t_0_100"] = f"{t100:.2f}"
    values["wot_shifts"] = ", ".join(f"{g}→{g + 1} at {v * 3.6:.0f} km/h ({n:.0f} rpm)" for g, v, n in shifts)
    traction_figure(all_upshifts(), figures)
    brake_rows = []
    for mu in (0.8, 0.5):
        mean, dist = braking(mu)
        brake_rows.append([f"{mu:g}", f"{mean:.2f}", f"{mean / (mu * GRAVITY_MPS2):.3f}", f"{dist:.1f}",
                           f"{kmh_to_mps(100.0) ** 2 / (2 * mu * GRAVITY_MPS2):.1f}"])  # fmt: skip
    values["braking_table"] = markdown_rows(
        ["μ", "mean decel. [m/s²]", "÷ μg", "distance [m]", "v²/2μg [m]"], brake_rows
    )
    values["schedule_table"] = schedule_table()
    log("identification")
    values.update(identification(figures))
    log("cost (three alternated 300 s runs per plant)")
    values.update(cost())
    values["paper_table"] = paper_runs(figures, log)
    return write_text(Path(out_dir) / NAME, fill(read_template(NAME), values, NAME))

"""``sil info``'s account of a flight's uncertainty: its table and what it drew."""

from __future__ import annotations

from typing import Any

from rich import box
from rich.console import Console
from rich.table import Table

from sil.experiment.scenario import Scenario
from sil.experiment.uncertainty.draws import drawn

__all__ = ["flight_draws", "print_uncertainty"]


def flight_draws(scenario: Scenario, n_uavs: int, n_ticks: int, attitude_steps_per_tick: int,
                 attitude_period_s: float) -> dict[str, Any] | None:
    """:func:`~sil.experiment.uncertainty.draws.drawn` of the scenario's uncertainty over a
    flight of ``n_uavs`` and ``n_ticks`` (``None``: no uncertainty)."""
    graph = scenario.formation(n_uavs)
    neighbours = [list(graph.neighbours(i)) for i in range(n_uavs)]
    return drawn(scenario.uncertainty, scenario.plant, neighbours, n_ticks,
                 attitude_steps_per_tick, attitude_period_s)


def print_uncertainty(console: Console, draws: dict[str, Any] | None) -> None:
    """The seed, the models and, per UAV, its true plant and wind; the links' losses."""
    if draws is None:
        console.print("uncertainty: none (the nominal plant, calm air, exact states, ideal "
                      "links)")
        return
    table = draws["table"]
    link, noise = table["link"], draws["noise"]
    noise_text = ", ".join(f"{k} {v:g}" for k, v in noise.items()
                           if isinstance(v, float) and v) or "none"
    console.print(f"[bold]uncertainty[/] (seed {table['seed']}): mismatch "
                  + ", ".join(f"{k} +-{v:g}" for k, v in table["mismatch"].items() if v)
                  + f" · noise {noise_text} · links: delay {link['delay_ticks']} ticks, loss "
                    f"{link['loss_probability']:g}")
    wind = {w["uav"]: w for w in draws["wind"]}
    rows = Table(title="drawn per UAV", box=box.SIMPLE_HEAD, pad_edge=False)
    for column in ("UAV", "mass\nkg", "true / nominal:\nmass arm Ixx Iyy Izz Jr",
                   "mean wind\nE N U m/s", "gust std\nu v w m/s"):
        rows.add_column(column, justify="right", no_wrap=True)
    for plant in draws["plants"]:
        ratio = plant["ratio"]
        w = wind.get(plant["uav"])
        rows.add_row(
            str(plant["uav"]), f"{plant['mass_kg']:.3f}",
            " ".join(f"{ratio[p]:.2f}" for p in ratio),
            " ".join(f"{v:+.1f}" for v in w["mean_m_s"]) if w else "calm",
            " ".join(f"{v:.2f}" for v in w["std_m_s"]) if w else "-")
    console.print(rows)
    if draws["links"]:
        console.print("links, messages lost of those due: " + ", ".join(
            f"{r['receiver']}<-{r['sender']} {r['lost']}/{r['due']}" for r in draws["links"]))

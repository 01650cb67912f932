"""What a flight's uncertainty drew, recomputed from its spec (``sil info``).

Every model draws from its own seeded stream and, but for the sensor noise's use of the state,
independently of the flight: each UAV's true plant (:mod:`.mismatch`), its wind, one sample per
attitude-loop step (:mod:`.dryden`), and each link's losses, one draw per tick
(:mod:`.link`).  So a log's spec and its number of ticks give back what was drawn, without the
draws in the log.  A vehicle that crashed stopped drawing its wind when it stopped flying: its
figures here cover the whole flight's ticks.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from controller.params import QuadrotorParams
from sil.experiment.uncertainty.spec import UncertaintySpec

__all__ = ["drawn"]

#: The drawn parameters reported, with their nominal names.
_PARAMETERS = ("mass_kg", "arm_length_m", "ixx", "iyy", "izz", "jr")


def drawn(spec: UncertaintySpec, plant: QuadrotorParams, neighbours: list[list[int]],
          n_ticks: int, attitude_steps_per_tick: int, attitude_period_s: float,
          ) -> dict[str, Any] | None:
    """The draws of ``spec`` over a flight of ``n_ticks`` TS ticks (``None``: no uncertainty).

    Parameters
    ----------
    spec : UncertaintySpec
    plant : QuadrotorParams
        The scenario's plant, around which each UAV's is drawn.
    neighbours : list of list of int
        UAV ``i``'s neighbours (0-based lists of 0-based ids, as
        :class:`controller.consensus.FormationGraph` has them).
    n_ticks, attitude_steps_per_tick, attitude_period_s
        The flight's ticks and its attitude loop.

    Returns
    -------
    dict or None
        ``{"table": spec.to_mapping(), "plants": [...], "wind": [...], "links": [...]}``: per
        UAV its true parameters and their ratio to ``plant``; per UAV its mean wind and the
        standard deviation of each gust component [m/s, ENU] (empty in calm air); per directed
        link ``i <- j`` the messages lost of those due to arrive within the flight (empty
        with no loss).
    """
    if spec.is_none:
        return None
    n = len(neighbours)
    plants = []
    for i in range(n):
        true = spec.plant(plant, i + 1)
        plants.append({"uav": i + 1, **{p: getattr(true, p) for p in _PARAMETERS},
                       "ratio": {p: getattr(true, p) / getattr(plant, p) if getattr(plant, p)
                                 else 1.0 for p in _PARAMETERS}})
    wind = []
    for i in range(n):
        gust = spec.gust(i + 1, attitude_period_s)
        if gust is None:
            break
        samples = gust.sample(n_ticks * attitude_steps_per_tick)
        wind.append({"uav": i + 1, "mean_m_s": samples.mean(axis=0).tolist(),
                     "std_m_s": samples.std(axis=0).tolist()})
    links = []
    if spec.link.loss_probability > 0.0:
        for i in range(n):
            for j in neighbours[i]:
                link = spec.neighbour_link(i + 1, j + 1)
                assert link is not None
                # each message arrives d ticks after it is sent, one a tick at most: what
                # the receiver holds changes once per arrival
                held = {link.deliver(k, k) for k in range(n_ticks)} - {None}
                due = max(0, n_ticks - spec.link.delay_ticks)
                links.append({"receiver": i + 1, "sender": j + 1, "due": due,
                              "lost": due - len(held), "delay_ticks": spec.link.delay_ticks})
    return {"table": spec.to_mapping(), "plants": plants, "wind": wind, "links": links,
            "noise": asdict(spec.noise)}


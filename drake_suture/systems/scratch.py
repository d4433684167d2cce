"""Per-Context scratch memory for the systems: Drake's idiom, a cache entry that depends on nothing.

A system that evaluates its own MultibodyPlant (the controller's model, the observer's)
needs a plant Context to set ``q, v`` into. Kept as a member, it would be shared by
every Context of the diagram (two simulations of one diagram, a cloned Context) and
carry one's values into the other. :func:`DeclarePlantScratch` instead declares a cache
entry allocated with its own plant Context in each system Context (``Clone`` copies it),
never invalidated (its only prerequisite is ``nothing_ticket``) and written in place: the
values in it are inputs to the computation at hand only, never read across calls.
:func:`DeclareScratch` is the same for any object (a memo of derived data, keyed by the
values it is derived from, kept per Context).
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer


def DeclareScratch(system: LeafSystem, allocate, description: str):
    """Declares per-Context scratch on ``system``: ``allocate()`` makes one for each Context.

    Returns ``scratch(context)`` → that Context's object (``scratch(None)``: a fresh one, for
    calls outside a simulation).
    """
    entry = system.DeclareCacheEntry(
        description, ValueProducer(allocate=lambda: AbstractValue.Make(allocate()), calc=lambda context, value: None),
        prerequisites_of_calc={system.nothing_ticket()})

    def scratch(context):
        if context is None:
            return allocate()
        return entry.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()

    return scratch


def DeclarePlantScratch(system: LeafSystem, plant, description: str = "plant scratch"):
    """Declares a scratch plant Context of ``plant`` on ``system`` (see :func:`DeclareScratch`)."""
    return DeclareScratch(system, plant.CreateDefaultContext, description)

# SPDX-License-Identifier: Apache-2.0
"""The method's components by name (``--components kalman,fct,cnn,pso,memory,cmc``) as tracker parameters."""

from __future__ import annotations

#: Component names the command line takes; kalman is always on, pso is the FCT hold's search (``fct.search``).
COMPONENTS = ("kalman", "fct", "cnn", "pso", "memory", "cmc")


def components_overrides(components: str | None) -> list[str]:
    """Return ``NAME=VALUE`` tracker parameter overrides switching on exactly the named components.

    Parameters
    ----------
    components : comma list of :data:`COMPONENTS` names, or None (no overrides: as configured)

    Raises
    ------
    ValueError
        Naming the unknown components and the known ones, or ``pso`` without ``fct`` (the swarm searches
        with the FCT classifier).
    """
    if components is None:
        return []
    chosen = {c.strip() for c in components.split(",") if c.strip()}
    unknown = chosen - set(COMPONENTS)
    if unknown:
        raise ValueError(f"--components: unknown {sorted(unknown)}; choose from {','.join(COMPONENTS)}")
    if "pso" in chosen and "fct" not in chosen:
        raise ValueError("--components: pso needs fct (it is the FCT hold's search, fct.search: pso)")
    return [f"use_{name}={name in chosen}" for name in ("fct", "cnn", "memory", "cmc")] + [
        f"fct.search={'pso' if 'pso' in chosen else 'grid'}"]

"""The command line's options that come from the library's registries: ``--method`` from the driver
registry (:mod:`facedrive.drivers`), each driver parameter with its default and help, ``--anchors``.

Every command that drives a mesh builds these the same way, so their names, choices and defaults
are the library's (tests/test_cli_options.py checks that every command's parsed defaults equal
the library's).
"""

from __future__ import annotations

import argparse

__all__ = ["method_option", "methods_option", "driver_options", "driver_params", "driver_param_values", "anchors_argument"]


def method_option(p, *, several: bool = False, aliases: tuple[str, ...] = ()) -> None:
    """``--method``, built from the one driver registry (:mod:`facedrive.drivers`), under one name.

    ``several``: a comma-separated list or ``all`` (``facedrive evaluate``). ``aliases`` are old
    spellings kept working (``--methods``, ``--driver``).
    """
    from .drivers import DEFAULT_DRIVER, canonical_driver_name, driver_names, driver_spec

    names = driver_names()
    listing = "; ".join(f"{n}: {driver_spec(n).help}" for n in names)
    old = f" ({', '.join(aliases)}: the old spelling)" if aliases else ""
    if several:
        p.add_argument("--method", *aliases, dest="method", default=DEFAULT_DRIVER, metavar="A,B|all",
                       help=f"drivers, comma-separated, or all: {listing} (default: {DEFAULT_DRIVER}){old}")
    else:
        p.add_argument("--method", *aliases, dest="method", type=canonical_driver_name, choices=names,
                       default=DEFAULT_DRIVER, metavar="NAME",
                       help=f"driver: {listing}; ltsa and lle mean the SSLPA ones (default: {DEFAULT_DRIVER}){old}")


def methods_option(value: str) -> list[str]:
    """The drivers of a several-method ``--method`` (comma-separated or ``all``)."""
    from .drivers import canonical_driver_name, driver_names, driver_spec

    if value == "all":
        return driver_names()
    return [driver_spec(canonical_driver_name(m.strip()), what="--method").name for m in value.split(",")]


def anchors_argument(p) -> None:
    from .anchors import ANCHORS_AUTO, ANCHORS_NONE

    p.add_argument("--anchors", metavar=f"{ANCHORS_AUTO}|{ANCHORS_NONE}|FILE", default=ANCHORS_AUTO,
                   help=f"vertices held at rest: {ANCHORS_AUTO} (default: vertices geodesically far from every "
                        f"marker, none when the markers cover the mesh), {ANCHORS_NONE}, or a file (same formats "
                        f"as --markers)")


def driver_options(p: argparse.ArgumentParser) -> None:
    """``--method``, each SSLPA parameter of the registry with its default and help, ``--anchors``, ``--prior``."""
    from .drivers import SSLPA_PARAMETERS

    g = p.add_argument_group("driver options (defaults chosen from benchmarks/bench_core.py; see "
                             "docs/method-choices.md)")
    method_option(g)
    for param in SSLPA_PARAMETERS:
        if param.flag:
            g.add_argument(param.flag, dest=param.name, action="store_const", const=param.flag_value,
                           default=param.default, help=f"SSLPA: {param.help}")
        else:
            g.add_argument(param.option, dest=param.name, type=param.type, choices=param.choices,
                           default=param.default, help=f"SSLPA: {param.help} (default: {param.default:g})"
                           if isinstance(param.default, float) else f"SSLPA: {param.help} (default: {param.default})")
    anchors_argument(g)
    g.add_argument("--prior", metavar="FILE.npz|DIR",
                   help="SSLPA: a learned prior from example displacements of the mesh (same formats as plan-markers "
                        "--training; a --rig file works too): fitted once, one extra fixed product per frame")


def driver_param_values(args) -> dict:
    """The chosen driver's own parameters as parsed (none for a baseline; a prior stays its file)."""
    from .drivers import driver_spec

    return {param.name: getattr(args, param.name) for param in driver_spec(args.method).parameters}


def driver_params(args, mesh) -> dict:
    """The chosen driver's own parameters from the command line, a ``--prior`` loaded against ``mesh``."""
    params = driver_param_values(args)
    if params and args.prior:
        from .prior import load_training

        params["prior"] = load_training(args.prior, mesh)
    return params

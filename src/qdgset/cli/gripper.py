"""``qdgset gripper check SPEC`` and ``qdgset gripper list`` (docs/grippers.md).

Imports of the gripper models and the figure are made inside the handlers: ``qdgset`` imports
every CLI module to build its parser, and trimesh and matplotlib would add seconds to
``qdgset --help``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from qdgset.paths import check_output_file


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("gripper", help="check a gripper spec, list the built-in grippers",
                       description="Grippers are data: a built-in name or a YAML spec naming a URDF or MJCF model (docs/grippers.md).")
    gs = p.add_subparsers(dest="gripper_command", metavar="SUBCOMMAND")
    gs.required = True
    c = gs.add_parser("check", help="print what a spec gives (opening, TCP, pads) and draw the open and closed hand")
    c.add_argument("spec", help="a built-in name (panda, wsg50) or a spec file (.yaml)")
    c.add_argument("--out", default=None, help="PNG of the open and closed hand (default SPEC_NAME.png in the current folder)")
    c.add_argument("--json", action="store_true", help="print the figures as JSON")
    c.set_defaults(func=run_check)
    ls = gs.add_parser("list", help="the built-in grippers and their openings")
    ls.set_defaults(func=run_list)


def run_check(args: argparse.Namespace) -> int:
    # lazy: see the module docstring
    from qdgset.grippers.hand import is_hand_file  # lazy: see the module docstring
    from qdgset.grippers.load import load_gripper
    from qdgset.report.gripper_figure import gripper_figure

    if is_hand_file(args.spec):
        return run_hand_check(args)
    spec = load_gripper(args.spec)
    out = check_output_file(args.out or f"{spec.name}.png", suffixes=(".png",))
    s = spec.summary()
    if args.json:
        print(json.dumps(s, indent=1))
    else:
        print(f"{spec.name} ({s['type']}): {s['description']}")
        if spec.linkage:
            dz = float(spec.finger_offset(spec.max_finger)[2])
            print(f"  opening {s['max_opening_m'] * 1000:.1f} mm ({s['closed_gap_m'] * 1000:.1f} mm apart when shut); parallel linkage: "
                  f"crank {spec.crank * 1000:.1f} mm turning {np.degrees(spec.max_finger):.1f}° per finger about y at "
                  f"x ±{spec.pivot_x * 1000:.1f} mm, z {spec.pivot_z * 1000:.1f} mm; the pads move {dz * 1000:+.1f} mm along z "
                  "from shut to open (heights below: at half opening)")
        else:
            print(f"  opening {s['max_opening_m'] * 1000:.1f} mm ({s['finger_travel_m'] * 1000:.1f} mm per finger, "
                  f"{s['closed_gap_m'] * 1000:.1f} mm apart when shut)")
        print(f"  grasp frame: palm top z {s['palm_z_m'] * 1000:.1f} mm, pads z {s['pad_z_m'][0] * 1000:.1f}–"
              f"{s['pad_z_m'][1] * 1000:.1f} mm, pad centre (TCP) z {s['tcp_z_m'] * 1000:.1f} mm, fingertips z "
              f"{s['fingertip_z_m'] * 1000:.1f} mm (finger depth {s['finger_depth_m'] * 1000:.1f} mm)")
        ext = s["hand_extent_m"]
        print(f"  hand {ext[0] * 1000:.0f} × {ext[1] * 1000:.0f} × {ext[2] * 1000:.0f} mm, pad {s['pad_size_m'][0] * 1000:.1f} × "
              f"{s['pad_size_m'][1] * 1000:.1f} mm (y × z)")
        force = "the protocol's (70 N, 0.1 m/s)" if s["force_from_protocol"] else f"{s['grasp_force_n']:g} N per finger, {s['close_speed_m_s']:g} m/s"
        print(f"  drive: {force}; masses: hand {s['hand_mass_kg']:g} kg, finger {s['finger_mass_kg']:g} kg")
        for k, v in s["sources"].items():
            print(f"  source, {k}: {v}")
        if spec.linkage:
            print("  simplified: read as a parallel linkage: each pad stays parallel on its crank's arc and one drive turns both "
                  "cranks (an underactuated finger's adaptive, encompassing grip is not modelled; docs/grippers.md)")
        for note in s.get("notes", []):
            print(f"  note: {note}")
    gripper_figure(spec, out)
    print(f"wrote {out}")
    return 0


def run_hand_check(args: argparse.Namespace) -> int:
    """``gripper check`` for a multi-finger hand's YAML (docs/grippers.md, "Hands")."""
    from qdgset.grippers.hand import load_hand  # lazy: see the module docstring
    from qdgset.report.hand_figure import hand_figure  # lazy: see the module docstring

    hand = load_hand(args.spec)
    out = check_output_file(args.out or f"{hand.name}.png", suffixes=(".png",))
    s = hand.summary()
    if args.json:
        print(json.dumps(s, indent=1))
    else:
        print(f"{hand.name} ({s['type']}): {s['description']}")
        syn, a, b, t, _ = max(hand.span_pairs(), key=lambda r: r[4])
        print(f"  hand: {len(hand.fingers)} fingers, {len(hand.joints)} actuated joints, {hand.mass:.4g} kg; span "
              f"{hand.span * 1000:.0f} mm (the widest gap across approach between opposing fingertips both 10 mm or more "
              f"ahead of the palm face: {a}+{b}, {syn} {t:.0%} closed), reach {hand.reach * 1000:.0f} mm (ahead of the "
              "grasp frame's origin along approach)")
        palm = hand.geom_points(hand.preshape)["palm"]
        print(f"  palm: its collision geometry spans z {palm[:, 2].min() * 1000:+.0f} to {palm[:, 2].max() * 1000:+.0f} mm "
              "along approach (frame.origin on the palm face: the top reads about 0, or a few mm where a bump stands out)")
        print(f"  opposition: {', '.join(a + '+' + b for a, b in hand.opposition)}" + (f" (thumb: {hand.thumb})" if hand.thumb else " (no thumb)"))
        for f in hand.fingers:
            print(f"  finger {f.name}: root {f.root}, joints {', '.join(f.joints)}")
        for j in s["joints"]:
            print(f"  joint {j['name']}: range [{j['range'][0]:.3g}, {j['range'][1]:.3g}], pre-shape {j['preshape']:.3g}, "
                  f"effort {j['effort']:g} ({j['effort_source']})")
        for syn in hand.synergies:
            moves = ", ".join(f"{n} {a:.3g}→{b:.3g}" for n, a, b in zip(syn.joints, syn.open, syn.closed))
            print(f"  synergy {syn.name}{' (derived)' if syn.derived else ''}: fingers {'+'.join(syn.fingers)}; {moves}")
            for a, b, g0, gmin, tmin, g1 in hand.closing_gaps(syn.name):
                crossed = " (the tips pass each other before the end)" if gmin < g1 - 0.005 else ""
                print(f"    {a}+{b} fingertips: {g0 * 1000:.0f} mm apart open, nearest {gmin * 1000:.0f} mm at "
                      f"{tmin:.0%}, {g1 * 1000:.0f} mm closed{crossed}")
        for k, v in s["sources"].items():
            print(f"  source, {k}: {v}")
        for note in s["notes"]:
            print(f"  note: {note}")
    hand_figure(hand, out)
    print(f"wrote {out}")
    return 0


def run_list(args: argparse.Namespace) -> int:
    from qdgset.grippers.load import BUILTIN, load_gripper  # lazy: see the module docstring

    for name in BUILTIN:
        g = load_gripper(name)
        print(f"{name:8s} {g.acronym_type:10s} opening {g.max_opening * 1000:5.1f} mm, pad centre z {g.tcp_z * 1000:5.1f} mm  {g.description}")
    return 0

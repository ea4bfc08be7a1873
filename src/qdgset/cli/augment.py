"""``qdgset augment MESH --n K [--range LO HI] [--seed S] --out DIR``: write K anisotropically
scaled copies of a mesh and the matrices used (``DIR/augmentations.json``).

Imports of meshes are made inside the handler: ``qdgset`` imports every CLI module to build its
parser, and trimesh would add a second to ``qdgset --help``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from qdgset.atomic import write_text_atomic
from qdgset.errors import ConfigError
from qdgset.paths import check_output_dir


def register(sub) -> None:
    p = sub.add_parser(
        "augment",
        help="write K anisotropically scaled copies of a mesh and their matrices",
        description=(
            "Write K augmentations of MESH: each scales it by D = diag(a1, a2, a3), ai ~ U[LO, HI], about the "
            "centre c of its axis-aligned bounding box (v' = c + D (v - c)), in the original mesh frame. "
            "Augmentation k depends only on the seed and k. Files: DIR/<stem>_augNNN.<fmt> and "
            "DIR/augmentations.json (file, 4x4 row-major matrix, factors, center, seed of each)."
        ),
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file (OBJ, STL, PLY, OFF, GLB/GLTF) or URDF")
    p.add_argument("--n", type=int, required=True, metavar="K", help="number of augmentations")
    p.add_argument("--range", type=float, nargs=2, default=(0.5, 1.5), metavar=("LO", "HI"),
                   help="range of each scale factor (default 0.5 1.5)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--start", type=int, default=0, metavar="I", help="index of the first augmentation (default 0)")
    p.add_argument("--key", default=None, help="object key mixed into the seed (default: none, seed and index only)")
    p.add_argument("--units", default="m", choices=["m", "cm", "mm", "in", "auto"],
                   help="length unit of MESH (default m; auto: mm when larger than 3 m)")
    p.add_argument("--format", default="obj", choices=["obj", "stl", "ply"], help="output mesh format (default obj)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from qdgset.objects.augment import augment_object  # lazy: see the module docstring
    from qdgset.objects.load import load_object_mesh

    if args.n < 1:
        raise ConfigError(f"--n must be at least 1, got {args.n}")
    if args.start < 0:
        raise ConfigError(f"--start must be >= 0, got {args.start}")

    lo, hi = args.range
    out = check_output_dir(args.out, create=False)
    mesh, report = load_object_mesh(args.mesh, units=args.units)
    augs = augment_object(mesh, args.n, seed=args.seed, low=lo, high=hi, key=args.key, start=args.start)
    check_output_dir(out)
    stem = Path(args.mesh).stem
    records = []
    for a in augs:
        fname = f"{stem}_aug{a.index:03d}.{args.format}"
        a.mesh.export(out / fname, file_type=args.format)
        records.append({"file": fname, **a.to_dict()})
    doc = {
        "source": os.fspath(Path(args.mesh).resolve()),
        "units_converted": report.units_converted,
        "seed": args.seed,
        "key": args.key,
        "range": [lo, hi],
        "center_definition": "centre of the axis-aligned bounding box of the source mesh (mesh frame, metres)",
        "convention": "v' = center + diag(factors) (v - center); matrix is that 4x4 affine map, row-major",
        "augmentations": records,
    }
    write_text_atomic(out / "augmentations.json", json.dumps(doc, indent=2))
    print(f"wrote {len(augs)} augmentations of {args.mesh} to {out} (matrices in {out / 'augmentations.json'})")
    return 0

"""Draw Orient's data flow as ``docs/architecture.svg`` (matplotlib, no Blender).

The picture is generated from the lists below — boxes (a module and what it
holds) and arrows (what flows between them) — so that it is redrawn, not
hand-edited, when the flow changes:

    .venv/bin/python tools/draw_architecture.py [--out docs/architecture.svg]   # or a .png path

The SVG is deterministic (fixed hash salt, no date), so an unchanged flow
gives an unchanged file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: name → (x, y, label, layer); x, y the box centre in figure units.
BOXES = {
    "base": (1.3, 6.0, "base station\n(serial / pty)", "outside"),
    "slimevr": (1.3, 7.4, "SlimeVR trackers\n(UDP 6969)", "outside"),
    "net": (4.9, 6.0, "core.net\nreader · codec · assembler\nslimevr (UDP receiver)", "core"),
    "takefile": (8.5, 6.0, "core.takefile\n.otake on disk", "core"),
    "mocap_file": (1.3, 4.2, "mocap file\nBVH · ASF/AMC\nDeepMimic · MVNX", "outside"),
    "mocap": (4.9, 4.2, "core.mocap, core.clip\nClip (truth motion)", "core"),
    "sim": (8.5, 4.2, "core.sim\nIMU models, noise presets", "core"),
    "take": (12.1, 5.1, "core.take.Take\nquaternions, unit acc.", "core"),
    "live": (8.5, 7.4, "core.net.live\nposture + tracker per frame", "core"),
    "body": (12.1, 3.0, "core.body\nBodyModel.fk", "core"),
    "trackers": (15.7, 3.0, "core.trackers\nInt · LP · ICT · CTKF · contact\nbody (default)", "core"),
    "evaluate": (15.7, 4.75, "core.evaluate\nmetrics vs truth", "core"),
    "addon": (19.3, 5.1, "orient_addon\nsidebar, keying,\nlive preview, import", "blender"),
    "export": (19.3, 3.0, "orient_addon\nconvert, worker_pool, export\n.blend · .fbx · .bvh", "blender"),
    "recording_files": (4.9, 2.4, "recordings\nMT Manager · MVNX · CSV", "outside"),
    "importer": (8.5, 2.4, "core.recording, core.importer\nplacement, body_dimensions", "core"),
    "cli": (8.5, 0.95, "core.cli, core.commands\ntrack · import · info · …", "core"),
    "orient": (15.7, 0.95, "orient_cli.py: the orient command\n(above both layers)", "top"),
}

#: (from, to, what flows).
ARROWS = (
    ("base", "net", "bytes"),
    ("slimevr", "net", "datagrams"),
    ("net", "takefile", "body frames"),
    ("takefile", "take", "read_take"),
    ("mocap_file", "mocap", "load_mocap"),
    ("mocap", "sim", "Clip"),
    ("sim", "take", "simulate → Take + Truth"),
    ("net", "live", "frames"),
    ("take", "body", "segment_quat"),
    ("body", "trackers", "posture (N×P×3)"),
    ("take", "trackers", "unit_acc_world"),
    ("trackers", "evaluate", "path, contacts"),
    ("trackers", "addon", "pelvis path"),
    ("live", "addon", "pose per frame"),
    ("addon", "export", "Action"),
    ("recording_files", "importer", "read, place"),
    ("importer", "take", "sparse Take"),
    ("orient", "cli", "core commands"),
    ("orient", "export", "convert"),
)

COLOURS = {"outside": "#eeeeee", "core": "#dbe9f6", "blender": "#fbe3c8", "top": "#dcefd6"}
BOX_W, BOX_H = 2.5, 1.05


def _edge(c, toward, pad=0.06):
    """Where the line from box centre ``c`` toward ``toward`` leaves the box."""
    dx, dy = toward[0] - c[0], toward[1] - c[1]
    t = min((BOX_W / 2 + pad) / abs(dx) if dx else float("inf"), (BOX_H / 2 + pad) / abs(dy) if dy else float("inf"))
    return c[0] + t * dx, c[1] + t * dy


def draw(out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams["svg.hashsalt"] = "orient-architecture"
    matplotlib.rcParams["svg.fonttype"] = "none"          # text stays text (searchable, small)
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    fig, ax = plt.subplots(figsize=(18, 7.5))
    ax.set_xlim(-0.1, 20.7)
    ax.set_ylim(-0.1, 8.1)
    ax.axis("off")
    for x, y, label, layer in BOXES.values():
        ax.add_patch(FancyBboxPatch((x - BOX_W / 2, y - BOX_H / 2), BOX_W, BOX_H, boxstyle="round,pad=0.04",
                                    facecolor=COLOURS[layer], edgecolor="#555555", linewidth=1.0))
        ax.text(x, y, label, ha="center", va="center", fontsize=8.5)
    for a, b, what in ARROWS:
        (x0, y0, *_), (x1, y1, *_) = BOXES[a], BOXES[b]
        p0, p1 = _edge((x0, y0), (x1, y1)), _edge((x1, y1), (x0, y0))
        ax.add_patch(FancyArrowPatch(p0, p1, arrowstyle="-|>", mutation_scale=12, color="#333333", linewidth=1.0))
        lift = 0.17 if abs(p1[1] - p0[1]) < 0.3 else 0.0            # above a horizontal arrow
        ax.text((p0[0] + p1[0]) / 2, (p0[1] + p1[1]) / 2 + lift, what, ha="center", va="center", fontsize=7.5,
                color="#1f4e79", bbox=dict(facecolor="white", edgecolor="none", pad=0.6))
    for i, (layer, text) in enumerate((("core", "core/ — pure Python, numpy/scipy, no bpy"),
                                       ("blender", "orient_addon/ — the Blender layer"),
                                       ("top", "orient_cli.py — the command line, above both"),
                                       ("outside", "outside the code"))):
        x = 5.2 * i
        ax.add_patch(FancyBboxPatch((x, -0.05), 0.25, 0.2, boxstyle="square,pad=0", facecolor=COLOURS[layer],
                                    edgecolor="#555555"))
        ax.text(x + 0.35, 0.05, text, fontsize=8.5, va="center")
    ax.set_title("Orient: data flow (generated by tools/draw_architecture.py)", fontsize=10)
    out.parent.mkdir(parents=True, exist_ok=True)
    fmt = out.suffix.lstrip(".") or "svg"
    fig.savefig(out, format=fmt, bbox_inches="tight", dpi=110,
                metadata={"Date": None} if fmt == "svg" else None)
    plt.close(fig)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "architecture.svg")
    args = ap.parse_args(argv)
    print(draw(args.out))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Writes the shipped asset library, assets/*.glb: small glTF 2.0 binaries built from boxes,
cylinders, frusta, tori and spheres, each part its own node and material (base colour), so
that the files are made by code here and never hand-edited. Python's standard library only.

    python3 tools/make_assets.py            # writes assets/*.glb (byte for byte the same each run)

Geometry is written in the world's convention (metres, Z up, X forward) and stored as glTF
wants it, +Y up: (x, y, z) -> (x, z, -y). Each asset stands on z = 0 and is centred in x, y.
Which class each asset is meant to be is in assets/README.md.
"""
import json
import math
import struct
from pathlib import Path

OUT = Path(__file__).resolve().parent.parent / "assets"


class Part:
    """Triangles of one colour: vertices (x, y, z) and index triples. A part with a `pivot`
    is a node placed there, its vertices stored relative to it, so that an animation turns it
    about that point."""

    def __init__(self, name, color, pivot=None):
        self.name, self.color, self.v, self.t, self.pivot = name, color, [], [], pivot

    def quad(self, a, b, c, d):
        n = len(self.v)
        self.v += [a, b, c, d]
        self.t += [(n, n + 1, n + 2), (n, n + 2, n + 3)]

    def box(self, centre, size):
        (cx, cy, cz), (sx, sy, sz) = centre, (s / 2 for s in size)
        p = lambda i, j, k: (cx + i * sx, cy + j * sy, cz + k * sz)
        # Each face counter-clockwise seen from outside.
        self.quad(p(-1, -1, -1), p(-1, 1, -1), p(1, 1, -1), p(1, -1, -1))  # bottom
        self.quad(p(-1, -1, 1), p(1, -1, 1), p(1, 1, 1), p(-1, 1, 1))  # top
        self.quad(p(-1, -1, -1), p(1, -1, -1), p(1, -1, 1), p(-1, -1, 1))  # -y
        self.quad(p(1, 1, -1), p(-1, 1, -1), p(-1, 1, 1), p(1, 1, 1))  # +y
        self.quad(p(-1, 1, -1), p(-1, -1, -1), p(-1, -1, 1), p(-1, 1, 1))  # -x
        self.quad(p(1, -1, -1), p(1, 1, -1), p(1, 1, 1), p(1, -1, 1))  # +x
        return self

    def frustum(self, a, b, r0, r1, segments=24, caps=True):
        """A cone frustum from point a (radius r0) to point b (radius r1)."""
        axis = [b[i] - a[i] for i in range(3)]
        length = math.sqrt(sum(x * x for x in axis))
        w = [x / length for x in axis]
        helper = (1.0, 0.0, 0.0) if abs(w[0]) < 0.9 else (0.0, 1.0, 0.0)
        u = cross(helper, w)
        u = [x / math.sqrt(sum(y * y for y in u)) for x in u]
        v = cross(w, u)
        ring = lambda c, r, k: tuple(
            c[i] + r * (math.cos(2 * math.pi * k / segments) * u[i] + math.sin(2 * math.pi * k / segments) * v[i])
            for i in range(3)
        )
        for k in range(segments):
            self.quad(ring(a, r0, k), ring(a, r0, k + 1), ring(b, r1, k + 1), ring(b, r1, k))
        if caps:
            for c, r, flip in ((a, r0, True), (b, r1, False)):
                if r <= 0:
                    continue
                n = len(self.v)
                self.v += [tuple(c)] + [ring(c, r, k) for k in range(segments)]
                for k in range(segments):
                    i, j = n + 1 + k, n + 1 + (k + 1) % segments
                    self.t.append((n, j, i) if flip else (n, i, j))
        return self

    def sphere(self, centre, radius, rings=10, segments=16):
        n = len(self.v)
        for i in range(rings + 1):
            phi = math.pi * i / rings
            for k in range(segments):
                th = 2 * math.pi * k / segments
                self.v.append((centre[0] + radius * math.sin(phi) * math.cos(th),
                               centre[1] + radius * math.sin(phi) * math.sin(th),
                               centre[2] + radius * math.cos(phi)))
        for i in range(rings):
            for k in range(segments):
                a, b = n + i * segments + k, n + i * segments + (k + 1) % segments
                c, d = a + segments, b + segments
                self.t += [(a, c, d), (a, d, b)]
        return self

    def torus(self, centre, radius, tube, axis_y=True, segments=32, sides=8):
        """A ring in the x-z plane (its axis along y), e.g. a wheel."""
        n = len(self.v)
        for k in range(segments):
            th = 2 * math.pi * k / segments
            for j in range(sides):
                ph = 2 * math.pi * j / sides
                r = radius + tube * math.cos(ph)
                self.v.append((centre[0] + r * math.cos(th), centre[1] + tube * math.sin(ph), centre[2] + r * math.sin(th)))
        for k in range(segments):
            for j in range(sides):
                a = n + k * sides + j
                b = n + k * sides + (j + 1) % sides
                c = n + ((k + 1) % segments) * sides + j
                d = n + ((k + 1) % segments) * sides + (j + 1) % sides
                self.t += [(a, c, d), (a, d, b)]
        return self

    def prism(self, outline, y0, y1):
        """A convex outline in the x-z plane (counter-clockwise seen from +y... from -y),
        extruded from y0 to y1."""
        m = len(outline)
        for k in range(m):
            (x0, z0), (x1, z1) = outline[k], outline[(k + 1) % m]
            self.quad((x0, y0, z0), (x1, y0, z1), (x1, y1, z1), (x0, y1, z0))
        for y, flip in ((y0, False), (y1, True)):
            n = len(self.v)
            self.v += [(x, y, z) for x, z in outline]
            for k in range(1, m - 1):
                self.t.append((n, n + k + 1, n + k) if flip else (n, n + k, n + k + 1))
        return self


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def gltf_frame(p):
    """World Z-up to glTF Y-up."""
    x, y, z = p
    return (x, z, -y)


def write_glb(path, parts, name, animation=None):
    """One node and one mesh per part, all children of a root node named `name`. With
    `animation` = (stride_m, times, {part name or `name`: [(kind, values)]}), one glTF
    animation: per listed node, `translation` (x, y, z in the world frame) or `rotation`
    (angles in degrees about the world's y axis) at each time."""
    binary, views, accessors, meshes, materials, nodes = bytearray(), [], [], [], [], []

    def add(data, kind, count, target=None, **extra):
        view = {"buffer": 0, "byteOffset": len(binary), "byteLength": len(data)}
        if target:
            view["target"] = target
        views.append(view)
        binary.extend(data)
        component = 5125 if kind == "SCALAR" and target == 34963 else 5126
        accessors.append({"bufferView": len(views) - 1, "componentType": component, "count": count, "type": kind, **extra})
        return len(accessors) - 1

    for part in parts:
        o = part.pivot
        pos = [gltf_frame((x - o[0], y - o[1], z - o[2]) if o else (x, y, z)) for x, y, z in part.v]
        lo = [min(p[i] for p in pos) for i in range(3)]
        hi = [max(p[i] for p in pos) for i in range(3)]
        add(struct.pack(f"<{3 * len(pos)}f", *[c for p in pos for c in p]), "VEC3", len(pos), 34962, min=lo, max=hi)
        add(struct.pack(f"<{3 * len(part.t)}I", *[i for t in part.t for i in t]), "SCALAR", 3 * len(part.t), 34963)
        materials.append({"name": part.name, "pbrMetallicRoughness": {
            "baseColorFactor": [*part.color, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.9}})
        meshes.append({"name": part.name, "primitives": [{
            "attributes": {"POSITION": len(accessors) - 2}, "indices": len(accessors) - 1,
            "material": len(materials) - 1, "mode": 4}]})
        node = {"name": part.name, "mesh": len(meshes) - 1}
        if part.pivot:
            node["translation"] = list(gltf_frame(part.pivot))
        nodes.append(node)
    nodes.append({"name": name, "children": list(range(len(parts)))})
    doc = {
        "asset": {"version": "2.0", "generator": "parallax tools/make_assets.py"},
        "scene": 0, "scenes": [{"name": name, "nodes": [len(nodes) - 1]}],
        "nodes": nodes, "meshes": meshes, "materials": materials,
        "accessors": accessors, "bufferViews": views,
    }
    if animation:
        stride, times, channels = animation
        index = {n["name"]: k for k, n in enumerate(nodes)}
        t = add(struct.pack(f"<{len(times)}f", *times), "SCALAR", len(times), min=[min(times)], max=[max(times)])
        samplers, targets = [], []
        for node_name, tracks in channels.items():
            for kind, values in tracks:
                if kind == "translation":
                    base = nodes[index[node_name]].get("translation", [0.0, 0.0, 0.0])
                    out = [c for v in values for c in [b + d for b, d in zip(base, gltf_frame(v))]]
                    data, count, typ = struct.pack(f"<{len(out)}f", *out), len(values), "VEC3"
                else:
                    # About the world's y, which is glTF's -z.
                    out = [c for a in values for c in (0.0, 0.0, -math.sin(math.radians(a) / 2), math.cos(math.radians(a) / 2))]
                    data, count, typ = struct.pack(f"<{len(out)}f", *out), len(values), "VEC4"
                samplers.append({"input": t, "output": add(data, typ, count), "interpolation": "LINEAR"})
                targets.append({"sampler": len(samplers) - 1, "target": {"node": index[node_name], "path": kind}})
        doc["animations"] = [{"name": "walk", "channels": targets, "samplers": samplers, "extras": {"stride_m": stride}}]
    doc["buffers"] = [{"byteLength": len(binary)}]
    text = json.dumps(doc, separators=(",", ":"), sort_keys=True).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    out = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + 8 + len(binary))
    out += struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(binary), b"BIN\0") + binary
    path.write_bytes(out)


ORANGE, WHITE, GREY, DARK, YELLOW = (0.9, 0.35, 0.05), (0.92, 0.92, 0.9), (0.55, 0.55, 0.53), (0.08, 0.08, 0.09), (0.95, 0.75, 0.1)


def traffic_cone():
    base = Part("base", DARK).box((0, 0, 0.015), (0.38, 0.38, 0.03))
    body = Part("cone", ORANGE)
    band = Part("band", WHITE)
    # 0.7 m tall, radius 0.16 at the base to 0.025 at the top; white bands at 40-50 % and 60-68 %.
    r = lambda z: 0.16 - (0.16 - 0.025) * (z - 0.03) / 0.67
    cuts = [0.03, 0.3, 0.37, 0.44, 0.49, 0.7]
    for k in range(len(cuts) - 1):
        (band if k in (1, 3) else body).frustum((0, 0, cuts[k]), (0, 0, cuts[k + 1]), r(cuts[k]), r(cuts[k + 1]), caps=k == len(cuts) - 2)
    return [base, body, band]


def bollard():
    post = Part("post", (0.25, 0.26, 0.28)).frustum((0, 0, 0), (0, 0, 0.8), 0.1, 0.1)
    cap = Part("cap", (0.25, 0.26, 0.28)).sphere((0, 0, 0.8), 0.1)
    band = Part("band", WHITE).frustum((0, 0, 0.62), (0, 0, 0.7), 0.102, 0.102, caps=False)
    return [post, cap, band]


def kerb():
    # 1 m of kerb stone, 15 cm deep, standing 12 cm above the road, its road-side top edge
    # chamfered by 3 cm.
    outline = [(-0.075, 0.0), (0.075, 0.0), (0.075, 0.12), (-0.045, 0.12), (-0.075, 0.09)]
    stone = Part("stone", (0.62, 0.61, 0.58))
    # Extruded along y: the outline's x is the stone's depth.
    stone.prism(outline, -0.5, 0.5)
    # Turn it so that its length runs along y (across the path) and its chamfer faces -x (the robot).
    stone.v = [(x, y, z) for x, y, z in stone.v]
    return [stone]


def pallet():
    wood = (0.72, 0.58, 0.4)
    top = Part("deck", wood)
    for k in range(5):
        top.box((-0.6 + 0.06 + k * 0.27, 0, 0.133), (0.12, 0.8, 0.022))
    blocks = Part("blocks", (0.6, 0.47, 0.32))
    for x in (-0.53, 0.0, 0.53):
        for y in (-0.35, 0.0, 0.35):
            blocks.box((x, y, 0.022 + 0.039), (0.14, 0.1, 0.078))
    bottom = Part("bottom", wood)
    for y in (-0.35, 0.0, 0.35):
        bottom.box((0, y, 0.011), (1.2, 0.1, 0.022))
    return [top, blocks, bottom]


def fence():
    # A 2.4 m picket fence, 1 m tall: slats 8 cm wide every 15 cm (a repetitive pattern, the
    # classic trap for block matching), two rails behind them, posts at the ends.
    slats = Part("slats", WHITE)
    for k in range(16):
        y = -1.125 + k * 0.15
        slats.box((0.0, y, 0.5), (0.02, 0.08, 1.0))
    rails = Part("rails", (0.8, 0.8, 0.78))
    for z in (0.25, 0.8):
        rails.box((0.03, 0, z), (0.04, 2.4, 0.08))
    posts = Part("posts", GREY)
    for y in (-1.2, 1.2):
        posts.box((0.03, y, 0.55), (0.08, 0.08, 1.1))
    return [slats, rails, posts]


def step():
    # A low step: 1.5 m wide, 0.6 m deep, 10 cm tall, a darker nosing on its front edge.
    block = Part("step", (0.68, 0.66, 0.62)).box((0.02, 0, 0.05), (0.56, 1.5, 0.1))
    nosing = Part("nosing", (0.3, 0.3, 0.3)).box((-0.28, 0, 0.05), (0.04, 1.5, 0.1))
    return [block, nosing]


def car():
    body = Part("body", (0.15, 0.25, 0.55)).box((0, 0, 0.62), (4.2, 1.78, 0.62))
    cabin = Part("cabin", (0.15, 0.25, 0.55)).box((-0.2, 0, 1.17), (2.2, 1.6, 0.48))
    glass = Part("windows", (0.1, 0.12, 0.14))
    glass.box((-0.2, 0, 1.19), (2.22, 1.62, 0.36))
    wheels = Part("wheels", DARK)
    for x in (-1.35, 1.35):
        for y in (-0.78, 0.78):
            wheels.frustum((x, y - 0.11, 0.32), (x, y + 0.11, 0.32), 0.32, 0.32)
    lights = Part("lights", WHITE)
    for y in (-0.65, 0.65):
        lights.box((2.1, y, 0.72), (0.02, 0.25, 0.1))
    return [body, cabin, glass, wheels, lights]


def bicycle():
    # A city bicycle, 1.75 m long: thin tubes (2.5-3.5 cm) and spoked wheels, the thin-structure case.
    frame = Part("frame", (0.7, 0.1, 0.1))
    rear, front = (-0.52, 0, 0.34), (0.52, 0, 0.34)
    crank, seat, head = (-0.05, 0, 0.3), (-0.2, 0, 0.85), (0.38, 0, 0.85)
    for a, b in ((rear, crank), (rear, seat), (crank, seat), (crank, head), (seat, head), (head, front)):
        frame.frustum(a, b, 0.016, 0.016, segments=8)
    bars = Part("bars", GREY)
    bars.frustum((0.36, 0, 0.85), (0.34, 0, 1.0), 0.012, 0.012, segments=8)
    bars.frustum((0.34, -0.28, 1.0), (0.34, 0.28, 1.0), 0.012, 0.012, segments=8)
    saddle = Part("saddle", DARK).box((-0.22, 0, 0.92), (0.26, 0.14, 0.05))
    wheels = Part("wheels", DARK)
    spokes = Part("spokes", GREY)
    for c in (rear, front):
        wheels.torus(c, 0.32, 0.018)
        for k in range(12):
            a = 2 * math.pi * k / 12
            spokes.frustum(c, (c[0] + 0.31 * math.cos(a), 0, c[2] + 0.31 * math.sin(a)), 0.003, 0.003, segments=4, caps=False)
    return [frame, bars, saddle, wheels, spokes]


# The person's walk: one cycle (two steps) a second, covering 1.4 m; each leg swings
# LEG_SWING degrees either way about its hip, each arm ARM_SWING about its shoulder against the
# leg on its side, and the body moves down or up as the legs swing so the lower foot stays on
# the ground.
WALK_STRIDE_M, LEG_SWING, ARM_SWING, HIP_Z = 1.4, 24.0, 18.0, 0.95
WALK_TIMES = [k / 16 for k in range(17)]


def person():
    # An adult, 1.75 m, standing (its rest pose), facing +x; each limb its own node, pivoted at
    # its hip or shoulder, so that the walk (person_walk) swings them.
    skin, shirt, trousers, shoes = (0.8, 0.6, 0.48), (0.2, 0.45, 0.7), (0.15, 0.15, 0.2), DARK
    head = Part("head", skin).sphere((0, 0, 1.63), 0.11)
    neck = Part("neck", skin).frustum((0, 0, 1.45), (0, 0, 1.53), 0.05, 0.05)
    torso = Part("torso", shirt).frustum((0, 0, 0.95), (0, 0, 1.47), 0.15, 0.19, segments=16)
    limbs = []
    for side, name in ((-1, "right"), (1, "left")):
        hip, foot = (0, side * 0.09, HIP_Z), (0.0, side * 0.1, 0.08)
        knee = (0.03, side * 0.095, 0.5)
        leg = Part(f"leg.{name}", trousers, pivot=hip)
        leg.frustum(hip, knee, 0.075, 0.06, segments=10)
        leg.frustum(knee, foot, 0.055, 0.045, segments=10)
        shoe = Part(f"shoe.{name}", shoes, pivot=hip).box((foot[0] + 0.05, side * 0.1, 0.04), (0.26, 0.1, 0.08))
        shoulder, hand = (0, side * 0.22, 1.42), (0.0, side * 0.25, 0.85)
        elbow = (0.0, side * 0.24, 1.13)
        arm = Part(f"arm.{name}", shirt, pivot=shoulder)
        arm.frustum(shoulder, elbow, 0.05, 0.045, segments=8)
        arm.frustum(elbow, hand, 0.042, 0.035, segments=8)
        limbs += [leg, shoe, arm]
    return [head, neck, torso] + limbs


def person_walk():
    """The walk as write_glb's `animation`: the legs' and arms' angles, the body's drop."""
    swing = [math.sin(2 * math.pi * t) for t in WALK_TIMES]
    channels = {}
    for side, name in ((1, "right"), (-1, "left")):
        legs = [side * LEG_SWING * s for s in swing]
        channels[f"leg.{name}"] = [("rotation", legs)]
        channels[f"shoe.{name}"] = [("rotation", legs)]
        channels[f"arm.{name}"] = [("rotation", [-side * ARM_SWING * s for s in swing])]
    # The body drops (or rises) by what the lowest point of the swung legs rose: a foot stays
    # on the ground.
    legs = [p for p in person() if p.name.startswith(("leg.", "shoe."))]

    def lowest(angle):
        low = math.inf
        for p in legs:
            a = math.radians(angle if p.name.endswith("right") else -angle)
            for x, _, z in p.v:
                dx, dz = x - p.pivot[0], z - p.pivot[2]
                low = min(low, p.pivot[2] - dx * math.sin(a) + dz * math.cos(a))
        return low

    rest = lowest(0.0)
    channels["person"] = [("translation", [(0.0, 0.0, rest - lowest(LEG_SWING * s)) for s in swing])]
    return WALK_STRIDE_M, WALK_TIMES, channels


ASSETS = {
    "traffic_cone": traffic_cone, "bollard": bollard, "kerb": kerb, "pallet": pallet,
    "fence": fence, "step": step, "car": car, "bicycle": bicycle, "person": person,
}

if __name__ == "__main__":
    OUT.mkdir(exist_ok=True)
    for name, make in ASSETS.items():
        write_glb(OUT / f"{name}.glb", make(), name, person_walk() if name == "person" else None)
        print(f"assets/{name}.glb", (OUT / f"{name}.glb").stat().st_size, "bytes")

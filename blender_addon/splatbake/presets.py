"""Material presets that behave like their names at the object's size.

What sets how a body moves under gravity is not E alone but ρ g h / E, its strain under its own
weight (docs/sim.md, "Can it hold itself up?"; `src/sim/slump.rs` warns above 0.25). Table A1's
E = 2000 Pa jelly taken with ρ = 1000 kg/m³ gives 2.5 for a 0.5 m Suzanne: a puddle. So each
preset is tuned at a reference height of 0.5 m (REFERENCE_HEIGHT) with physical densities and an E
that gives it its character there:

| preset | ρ g h / E at 0.5 m | character |
|---|---|---|
| jelly (E 30 kPa, gelatine's 10–50 kPa) | 0.16 | wobbles, holds its shape |
| watermelon rind / flesh / seed (Table A1's ratios 2 : 1 : 10, ×25) | 0.10 / 0.20 / 0.02 | holds, bounces (a hard hit breaks it at some dx only: docs/blender.md) |
| sand (E 150 kPa) | 0.05 (barely compressed) | piles at its friction angle |
| milk (bulk stiffness E 100 kPa) | 0.05 (≈5 % compression) | flows |
| rigid (E 1 MPa) | 0.007 | does not deform |

With **Stiffness follows size** on (the scene setting, default) E is scaled by h / 0.5 m for each
object, h its height along gravity, so ρ g h / E, and with it the look (Froude similarity: the
wobble's period scales like √(h / g), as a falling body's does), is the same for a 5 cm jelly
and a 5 m one. Off, every object gets the 0.5 m values. Custom materials are never scaled.
"""

# The height (m) every preset below is tuned at.
REFERENCE_HEIGHT = 0.5
# Above this strain under its own weight a body meant to keep its shape slumps (src/sim/slump.rs).
SLUMP_STRAIN = 0.25
# Models meant to keep their shape elastically (sim::params::ModelKind::holds_its_shape).
SHAPE_HOLDING_MODELS = ("fixed_corotated", "neo_hookean", "nacc")

# NACC parameters shared by the table's fruit rows: alpha0 -0.04, xi 2, M 2.36.
_FRUIT = {"model": "nacc", "alpha0": -0.04, "xi": 2.0, "M": 2.36}

PRESETS = {
    "jelly": {"model": "nacc", "E": 3.0e4, "nu": 0.45, "rho": 1000.0, "alpha0": -0.5, "beta": 1.0, "xi": 2.0, "M": 2.36},
    "watermelon_rind": dict(_FRUIT, E=5.0e4, nu=0.38, rho=1000.0, beta=2.0),
    "watermelon_flesh": dict(_FRUIT, E=2.5e4, nu=0.38, rho=1000.0, beta=0.6),
    "watermelon_seed": dict(_FRUIT, E=2.5e5, nu=0.38, rho=1000.0, beta=5.0),
    "sand": {"model": "nacc", "E": 1.5e5, "nu": 0.05, "rho": 1600.0, "alpha0": -0.04, "beta": 0.01, "xi": 1.0, "M": 2.36},
    # Not in Table A1: a weakly compressible fluid and a stiff body in the same units.
    "milk": {"model": "fluid", "E": 1.0e5, "nu": 0.3, "rho": 1030.0},
    "rigid": {"model": "rigid", "E": 1.0e6, "nu": 0.3, "rho": 1500.0},
}

PRESET_ITEMS = [
    ("jelly", "Jelly", "NACC jelly: E 30 kPa at 0.5 m (gelatine), nu 0.45, alpha0 -0.5, beta 1; wobbles and holds"),
    ("watermelon_rind", "Watermelon rind", "NACC, E 50 kPa at 0.5 m, beta 2 (Table A1's ratios)"),
    ("watermelon_flesh", "Watermelon flesh", "NACC, E 25 kPa at 0.5 m, beta 0.6 (Table A1's ratios)"),
    ("watermelon_seed", "Watermelon seed", "NACC, E 250 kPa at 0.5 m, beta 5 (Table A1's ratios)"),
    ("sand", "Sand", "NACC sand (Table A1: nu 0.05, beta 0.01, xi 1), E 150 kPa at 0.5 m: piles"),
    ("milk", "Milk", "Weakly compressible fluid, 5 % compression at 0.5 m: flows"),
    ("rigid", "Rigid", "A very stiff body (a sugar core, a bullet)"),
    ("custom", "Custom", "Parameters set by hand below (never scaled with size)"),
]

MODEL_ITEMS = [
    ("nacc", "NACC (Cam-Clay)", "Non-associated Cam-Clay with the paper's return map"),
    ("fixed_corotated", "Fixed corotated", "Elastic jelly"),
    ("neo_hookean", "Neo-Hookean", "Elastic"),
    ("drucker_prager", "Drucker-Prager", "Sand"),
    ("fluid", "Fluid", "Weakly compressible fluid"),
    ("rigid", "Rigid", "Very stiff body"),
]


def at_size(preset, height, follow_size=True):
    """The preset's parameters for an object `height` metres tall along gravity: E scaled by
    height / REFERENCE_HEIGHT when `follow_size`, so ρ g h / E stays the preset's."""
    entry = dict(PRESETS[preset])
    if follow_size and height > 0.0:
        entry["E"] = float(f"{entry['E'] * height / REFERENCE_HEIGHT:.4g}")
    return entry


def sag(entry, height, g=9.81):
    """ρ g h / E: the strain at the base of a body of this material, `height` tall, under gravity g."""
    return float(entry["rho"]) * g * height / float(entry["E"])


def slump_warning(object_name, material_name, entry, height, g=9.81):
    """A sentence when a shape-holding material would slump under its own weight (the same test
    and threshold as `splatbake plan`), else None."""
    if entry.get("model") not in SHAPE_HOLDING_MODELS or height <= 0.0 or g <= 0.0:
        return None
    strain = sag(entry, height, g)
    if strain <= SLUMP_STRAIN:
        return None
    holding = float(entry["rho"]) * g * height / 0.1
    return (
        f"{object_name} ({height:.2f} m tall) would slump under its own weight: material {material_name} "
        f"(E {float(entry['E']):g} Pa, rho {float(entry['rho']):g} kg/m³) sags by rho g h / E = {strain:.2f}, "
        f"above {SLUMP_STRAIN}; E of at least {holding:.3g} Pa holds it within 10 %, or pick a preset"
    )

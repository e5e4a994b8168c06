"""Material presets from the GaussianFluent paper's Table A1 (plus milk and rigid, which the table
does not list). E in Pa as in the table. Densities are in kg/m³, the scene file's unit: the table's
ρ column reads 2 for every row in unstated units, so fruit and jelly take water's 1000 (as the
built-in demo does), sand 1600, milk 1030, a rigid body 1500."""

# NACC parameters shared by the table's fruit rows: alpha0 -0.04, xi 2, M 2.36.
_FRUIT = {"model": "nacc", "alpha0": -0.04, "xi": 2.0, "M": 2.36}

PRESETS = {
    "jelly": {"model": "nacc", "E": 2000.0, "nu": 0.45, "rho": 1000.0, "alpha0": -0.5, "beta": 1.0, "xi": 2.0, "M": 2.36},
    "watermelon_rind": dict(_FRUIT, E=2000.0, nu=0.38, rho=1000.0, beta=2.0),
    "watermelon_flesh": dict(_FRUIT, E=1000.0, nu=0.38, rho=1000.0, beta=0.6),
    "watermelon_seed": dict(_FRUIT, E=1.0e4, nu=0.38, rho=1000.0, beta=5.0),
    "sand": {"model": "nacc", "E": 50.0, "nu": 0.05, "rho": 1600.0, "alpha0": -0.04, "beta": 0.01, "xi": 1.0, "M": 2.36},
    # Not in Table A1: a weakly compressible fluid and a stiff body in the same units.
    "milk": {"model": "fluid", "E": 1000.0, "nu": 0.3, "rho": 1030.0},
    "rigid": {"model": "rigid", "E": 2.0e4, "nu": 0.3, "rho": 1500.0},
}

PRESET_ITEMS = [
    ("jelly", "Jelly", "NACC jelly (Table A1: E 2000, nu 0.45, alpha0 -0.5, beta 1)"),
    ("watermelon_rind", "Watermelon rind", "NACC, E 2000, beta 2 (Table A1)"),
    ("watermelon_flesh", "Watermelon flesh", "NACC, E 1000, beta 0.6 (Table A1)"),
    ("watermelon_seed", "Watermelon seed", "NACC, E 1e4, beta 5 (Table A1)"),
    ("sand", "Sand", "NACC sand castle (Table A1: E 50, nu 0.05, beta 0.01, xi 1)"),
    ("milk", "Milk", "Weakly compressible fluid"),
    ("rigid", "Rigid", "A very stiff body (a sugar core, a bullet)"),
    ("custom", "Custom", "Parameters set by hand below"),
]

MODEL_ITEMS = [
    ("nacc", "NACC (Cam-Clay)", "Non-associated Cam-Clay with the paper's return map"),
    ("fixed_corotated", "Fixed corotated", "Elastic jelly"),
    ("neo_hookean", "Neo-Hookean", "Elastic"),
    ("drucker_prager", "Drucker-Prager", "Sand"),
    ("fluid", "Fluid", "Weakly compressible fluid"),
    ("rigid", "Rigid", "Very stiff body"),
]

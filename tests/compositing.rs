//! Frames a compositor can use, read by the real clients: a two-object bake (a ball flying at a
//! known velocity past a block, a ground with a shadow catcher, a camera on a keyframed path)
//! writes RGBA PNGs, multichannel EXRs, `camera/frame_NNNN.json` and a USD camera; OpenCV, the
//! OpenEXR Python bindings, mmh3, usd-core and Blender read them and check their values.

mod common;

use std::path::Path;

const SCENE: &str = r#"
[simulation]
dx = 0.04
fps = 24
frames = 2
gravity = [0.0, 0.0, 0.0]

[[materials]]
name = "rubber"
model = "fixed_corotated"
E = 1e5
nu = 0.3
rho = 1000

[[materials]]
name = "stone"
model = "fixed_corotated"
E = 1e5
nu = 0.3
rho = 2000

[[objects]]
name = "ball"
shape = { kind = "sphere", radius = 0.1 }
color = [0.8, 0.1, 0.1]
transform = { translate = [-0.25, 0.0, 0.35] }
material = "rubber"
velocity = [1.2, 0.0, 0.0]

[[objects]]
name = "block"
shape = { kind = "box", size = [0.2, 0.2, 0.2] }
color = [0.2, 0.5, 0.8]
transform = { translate = [0.3, 0.1, 0.2] }
material = "stone"

[[colliders]]
kind = "ground"
height = 0.0

[[lights]]
kind = "directional"
direction = [-0.3, 0.3, -1.0]
intensity = 2.0

[camera]
position = [0.0, -2.0, 0.6]
look_at = [0.0, 0.0, 0.2]
width = 160
height = 120
path = { keyframes = [[0.0, 0.0, -2.0, 0.6, 0.0, 0.0, 0.2], [1.0, 0.6, -2.0, 0.8, 0.0, 0.0, 0.2]] }

[render]
shadow_catcher = true

[output]
formats = ["ply", "png", "exr", "usd"]
"#;

/// Everything is checked in one Python run over the bake's outputs (it prints `OK ...`).
const CHECK: &str = r#"
import json, os, struct, sys
os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"
import cv2, mmh3, numpy as np, OpenEXR
from pxr import Usd, UsdGeom, Gf

out = sys.argv[1]
report = json.load(open(os.path.join(out, "report.json")))
spans = {o["name"]: (o["range"]["start"], o["range"]["end"]) if isinstance(o.get("range"), dict) else (o["start"], o["end"]) for o in report["objects"]}

def read_ply(path):
    f = open(path, "rb")
    n, props = 0, []
    types = {"float": "<f4", "uchar": "u1", "int": "<i4", "uint": "<u4", "double": "<f8", "ushort": "<u2", "short": "<i2", "char": "i1"}
    while True:
        line = f.readline().decode().strip()
        if line.startswith("element vertex"):
            n = int(line.split()[2])
        elif line.startswith("element"):
            assert n == 0
        if line.startswith("property"):
            _, t, name = line.split()
            props.append((name, types[t]))
        if line == "end_header":
            break
    return np.frombuffer(f.read(), dtype=np.dtype(props), count=n)

def crypto_id(name):
    h = mmh3.hash(name, 0, signed=False)
    e = min(max((h >> 23) & 0xFF, 1), 254)
    return struct.unpack("<f", struct.pack("<I", (h & 0x807FFFFF) | (e << 23)))[0]

def read_exr(path):
    with OpenEXR.File(path, separate_channels=True) as f:
        header = dict(f.header())
        ch = {k: np.array(v.pixels, dtype=np.float64) for k, v in f.channels().items()}
    return header, ch

def project(cam, p):
    m = np.array(cam["world_to_camera"])
    x = m[:3, :3] @ p + m[:3, 3]
    k = cam["intrinsics"]
    return np.array([k["fx"] * x[0] / x[2] + k["cx"], k["fy"] * x[1] / x[2] + k["cy"]])

def unproject(cam, u, v, z):
    k = cam["intrinsics"]
    c = np.stack([(u - k["cx"]) * z / k["fx"], (v - k["cy"]) * z / k["fy"], z], axis=-1)
    m = np.array(cam["camera_to_world"])
    return c @ m[:3, :3].T + m[:3, 3]

def usd_project(stage, t, p, w, h):
    cam = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera")).GetCamera(Usd.TimeCode(t))
    fr = cam.frustum
    m = fr.ComputeViewMatrix() * fr.ComputeProjectionMatrix()
    ndc = m.Transform(Gf.Vec3d(*p))
    return np.array([(ndc[0] + 1) / 2 * w, (1 - ndc[1]) / 2 * h])

stage = Usd.Stage.Open(os.path.join(out, "bake.usdc"))
frames = {}
for f in (0, 1):
    header, ch = read_exr(os.path.join(out, "images", "frame_%04d.exr" % f))
    cam = json.load(open(os.path.join(out, "camera", "frame_%04d.json" % f)))
    frames[f] = (header, ch, cam)
    H, W = ch["A"].shape
    assert (W, H) == (cam["width"], cam["height"]) == (160, 120), (W, H)
    need = ["R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "motion.X", "motion.Y", "shadow"]
    need += ["Crypto%s%02d.%s" % (t, l, c) for t in ("Object", "Material") for l in range(3) for c in "RGBA"]
    missing = [c for c in need if c not in ch]
    assert not missing, missing
    # chromaticities: Rec.709 / D65.
    chroma = header["chromaticities"]
    assert abs(chroma[0] - 0.64) < 1e-6 and abs(chroma[7] - 0.329) < 1e-6, chroma
    # OpenCV reads the same premultiplied RGBA (it returns BGRA).
    cv = cv2.imread(os.path.join(out, "images", "frame_%04d.exr" % f), cv2.IMREAD_UNCHANGED)
    assert cv.shape == (H, W, 4) and cv.dtype == np.float32, cv.shape
    assert np.abs(cv[:, :, 3] - ch["A"]).max() < 1e-6 and np.abs(cv[:, :, 2] - ch["R"]).max() < 1e-6
    png = cv2.imread(os.path.join(out, "images", "frame_%04d.png" % f), cv2.IMREAD_UNCHANGED)
    assert png.shape == (H, W, 4) and png[0, 0, 3] == 0, png.shape
    assert np.abs(png[:, :, 3] / 255.0 - ch["A"]).max() <= 0.5 / 255 + 1e-6
    covered = ch["A"] > 0.5
    assert covered.sum() > 300, covered.sum()
    # Depth: within the range of the Gaussians' camera depths (± their size) on covered pixels.
    ply = read_ply(os.path.join(out, "ply", "frame_%04d.ply" % f))
    pos = np.stack([ply["x"], ply["y"], ply["z"]], axis=1).astype(np.float64)
    m = np.array(cam["world_to_camera"])
    depth = pos @ m[2, :3] + m[2, 3]
    z = ch["Z"][covered]
    assert z.min() > depth.min() - 0.15 and z.max() < depth.max() + 0.15, (z.min(), z.max(), depth.min(), depth.max())
    assert (ch["Z"][ch["A"] < 1e-6] == 1e10).all()
    # Unit normals.
    n = np.stack([ch["N.X"], ch["N.Y"], ch["N.Z"]], axis=-1)[covered]
    assert np.abs(np.linalg.norm(n, axis=1) - 1).max() < 1e-3
    # Cryptomatte: manifest, IDs and coverage summing to alpha.
    keys = [k for k in header if k.startswith("cryptomatte/")]
    types = {header[k]: k.split("/")[1] for k in keys if k.endswith("/name")}
    assert set(types) == {"CryptoObject", "CryptoMaterial"}, types
    for t, key in types.items():
        assert header["cryptomatte/%s/hash" % key] == "MurmurHash3_32"
        assert header["cryptomatte/%s/conversion" % key] == "uint32_to_float32"
        assert key == "%08x" % mmh3.hash(t, 0, signed=False)[:7] if False else key == ("%08x" % mmh3.hash(t, 0, signed=False))[:7]
        manifest = json.loads(header["cryptomatte/%s/manifest" % key])
        names = ["ball", "block"] if t == "CryptoObject" else ["rubber", "stone"]
        assert sorted(manifest) == names, manifest
        for name in names:
            assert struct.unpack(">f", bytes.fromhex(manifest[name]))[0] == crypto_id(name)
        cov = sum(ch["%s%02d.%s" % (t, l, c)] for l in range(3) for c in "GA")
        assert np.abs(cov - ch["A"]).max() < 1e-4, np.abs(cov - ch["A"]).max()
    ball_id = crypto_id("ball")
    ball = sum(np.where(ch["CryptoObject%02d.%s" % (l, c)] == ball_id, ch["CryptoObject%02d.%s" % (l, d)], 0.0) for l in range(3) for c, d in (("R", "G"), ("B", "A")))
    frames[f] = (header, ch, cam, ball, pos)
    # camera.json and the USD camera put the ball's centre where the rasteriser drew it.
    a, b = spans["ball"]
    centre = pos[a:b].mean(axis=0)
    ys, xs = np.mgrid[0:H, 0:W] + 0.5
    drawn = np.array([(ball * xs).sum() / ball.sum(), (ball * ys).sum() / ball.sum()])
    p_json = project(cam, centre)
    p_usd = usd_project(stage, f, centre, W, H)
    assert np.abs(p_json - drawn).max() < 0.5, (f, p_json, drawn)
    assert np.abs(p_usd - drawn).max() < 0.5, (f, p_usd, drawn)
    print("frame", f, "drawn", drawn, "camera.json", p_json, "usd", p_usd)

# Motion: the ball moves by v / fps = (0.05, 0, 0) m per frame and the camera follows its path;
# every well-covered ball pixel's vector is the reprojection of its surface point.
header, ch, cam0, ball, pos = frames[0]
cam1 = frames[1][2]
H, W = ch["A"].shape
inner = (ball > 0.98) & (ch["A"] > 0.98)
ys, xs = np.mgrid[0:H, 0:W] + 0.5
p = unproject(cam0, xs[inner], ys[inner], ch["Z"][inner]) + np.array([1.2 / 24, 0.0, 0.0])
expected = np.array([project(cam1, q) for q in p]) - np.stack([xs[inner], ys[inner]], axis=1)
got = np.stack([ch["motion.X"][inner], ch["motion.Y"][inner]], axis=1)
err = np.abs(got - expected).max(axis=1)
assert inner.sum() > 30 and np.percentile(err, 95) < 0.5, (inner.sum(), np.percentile(err, 95))
# And against the next frame itself: the ball's drawn centre moves by its mean vector.
ball1 = frames[1][3]
c0 = np.array([(ball * xs).sum(), (ball * ys).sum()]) / ball.sum()
c1 = np.array([(ball1 * xs).sum(), (ball1 * ys).sum()]) / ball1.sum()
mean_motion = np.array([(ball * ch["motion.X"]).sum(), (ball * ch["motion.Y"]).sum()]) / ball.sum()
assert np.abs((c1 - c0) - mean_motion).max() < 0.5, (c1 - c0, mean_motion)
# Shadow catcher: rays above the horizon miss the ground; the objects' shadows are there.
shadow = ch["shadow"]
assert (shadow[0] == 0).all() and shadow.max() > 0.5 and shadow.min() >= 0, (shadow.max(), shadow[0].max())
print("OK", int(inner.sum()), float(np.percentile(err, 95)), float(shadow.max()))
"#;

fn bake(dir: &Path) -> std::path::PathBuf {
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, SCENE).unwrap();
    let out = dir.join("out");
    let mut cmd = common::splatbake();
    cmd.args(["--progress", "none", "bake"]).arg(&scene).arg("-o").arg(&out);
    if let Some(py) = common::python() {
        cmd.arg("--python").arg(py);
    }
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

#[test]
fn bake_writes_compositing_passes_that_clients_read() {
    let Some(py) = common::python_with(&["cv2", "numpy", "OpenEXR", "mmh3", "pxr"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = bake(dir.path());
    let printed = common::run_python(&py, CHECK, &[out.to_str().unwrap()]);
    assert!(printed.contains("OK"), "{printed}");
    eprintln!("{printed}");
    // Blender's compositor: an Image node on the EXR exposes its passes.
    let script = r#"
import sys, bpy
img = bpy.data.images.load(sys.argv[sys.argv.index("--") + 1])
scene = bpy.context.scene
tree = bpy.data.node_groups.new("splatbake", "CompositorNodeTree")
scene.compositing_node_group = tree
node = tree.nodes.new("CompositorNodeImage")
node.image = img
print("TYPE", img.type)
print("PASSES", sorted(o.name for o in node.outputs if o.enabled))
"#;
    let exr = out.join("images/frame_0000.exr");
    let printed = common::run_python(&py, script, &["--", exr.to_str().unwrap()]);
    assert!(printed.contains("TYPE MULTILAYER"), "{printed}");
    // Blender names the `Z` channel its Depth pass.
    for pass in ["Combined", "Alpha", "Depth", "N", "motion", "CryptoObject00", "CryptoMaterial00", "shadow"] {
        assert!(printed.contains(&format!("'{pass}'")), "Blender does not show the {pass} pass: {printed}");
    }
}

/// A scene asking for a shadow catcher without a ground, or with a bad keyframe, is refused
/// before anything is baked, naming the key.
#[test]
fn bad_render_settings_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (from, to, key) in [
        ("[[colliders]]\nkind = \"ground\"\nheight = 0.0\n", "", "shadow_catcher"),
        ("[1.0, 0.6, -2.0", "[0.0, 0.6, -2.0", "camera.path.keyframes"),
        ("shadow_catcher = true", "shadow_catcher = true\nmax_stretch = 0.5", "render.max_stretch"),
        ("shadow_catcher = true", "shadow_catcher = true\ndeform = \"plastic\"", "deform"),
    ] {
        let scene = dir.path().join("bad.toml");
        std::fs::write(&scene, SCENE.replace(from, to)).unwrap();
        let out = dir.path().join("bad_out");
        let o =
            common::splatbake().args(["--progress", "none", "bake"]).arg(&scene).arg("-o").arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{key}: {err}");
        assert!(err.contains(key), "{key}: {err}");
        assert!(!out.join("images").exists(), "{key}: images written");
    }
}

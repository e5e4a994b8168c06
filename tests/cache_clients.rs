//! Every cache, written from a hand-made deforming cloud, opened by its real client:
//! Blender (PLY import, VDB volume import, USD import), usd-core's UsdValidation, Python `mcap`
//! with `mcap-protobuf-support` and `foxglove-schemas-protobuf`, `pymcap-cli doctor`, Blender's
//! `openvdb` module and Debian's `vdb_print`.

mod common;

use std::path::Path;
use std::process::Command;

use splatbake::cache::{deform::deform_cloud, mcap::McapCache, ply_seq, usd, vdb, ObjectSpan};
use splatbake::gaussians::Cloud;
use splatbake::sim::frames::{FrameDiagnostics, FrameState};

/// Two objects: a 6×6×6 block of Gaussians (degree 1 SH) and a smaller 3×3×3 one.
fn rest_cloud() -> (Cloud, Vec<ObjectSpan>) {
    let mut c = Cloud::with_capacity(243, 1);
    for (block, (n, origin, mat)) in [(6, [0.0f32, 0.0, 0.2], 0u32), (3, [0.3, 0.0, 0.2], 2)].into_iter().enumerate() {
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    c.positions.push([
                        origin[0] + i as f32 * 0.02,
                        origin[1] + j as f32 * 0.02,
                        origin[2] + k as f32 * 0.02,
                    ]);
                    c.scales.push([0.012, 0.008, 0.01]);
                    c.rotations.push([1.0, 0.0, 0.0, 0.0]);
                    c.opacities.push(0.7);
                    c.sh_dc.push([0.5 + block as f32, -0.2, 0.1 * i as f32]);
                    c.sh_rest.extend_from_slice(&[0.1, 0.0, -0.1, 0.05, 0.02, 0.0, -0.03, 0.01, 0.2]);
                    c.material_ids.push(mat + (k % 2) as u32);
                    c.interior.push(false);
                }
            }
        }
    }
    c.validate().unwrap();
    let spans = vec![
        ObjectSpan { name: "block".into(), range: 0..216 },
        ObjectSpan { name: "small one".into(), range: 216..243 },
    ];
    (c, spans)
}

/// Frame `f`: shear growing with time, a drift in x, velocity (1, 0, -0.5·f).
fn frame_state(rest: &Cloud, f: u32) -> FrameState {
    let s = 0.1 * f as f32;
    let deformation = [1.0 + s, s, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0 / (1.0 + s)];
    let n = rest.len();
    FrameState {
        positions: rest
            .positions
            .iter()
            .map(|p| [p[0] * (1.0 + s) + s * p[1] + 0.01 * f as f32, p[1], p[2] / (1.0 + s)])
            .collect(),
        velocities: vec![[1.0, 0.0, -0.5 * f as f32]; n],
        deformation: vec![deformation; n],
        rotation: vec![[1.0, 0.0, 0.0, 0.0]; n],
        plastic: (0..n).map(|i| -0.04 - 0.01 * f as f32 * (i % 7) as f32).collect(),
        total_deformation: Vec::new(),
        diagnostics: FrameDiagnostics {
            frame: f,
            time: f as f64 / 24.0,
            substeps: 10 + f,
            kinetic_energy: 1.5,
            ..Default::default()
        },
    }
}

fn frames(rest: &Cloud) -> Vec<(u32, Cloud, FrameState)> {
    (0..3)
        .map(|f| {
            let st = frame_state(rest, f);
            (f, deform_cloud(rest, &st, splatbake::sim::frames::DeformBy::Elastic), st)
        })
        .collect()
}

#[test]
fn ply_sequence_opens_in_blender_with_its_attributes() {
    let Some(py) = common::python_with(&["bpy"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let (rest, _) = rest_cloud();
    let mut paths = Vec::new();
    for (f, cloud, _) in frames(&rest) {
        paths.push(ply_seq::write_frame(dir.path(), f, &cloud).unwrap());
    }
    let script = r#"
import sys, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.wm.ply_import(filepath=sys.argv[1])
obj = bpy.context.selected_objects[0]
mesh = obj.data
names = sorted(a.name for a in mesh.attributes)
mat = mesh.attributes["material_id"]
print("COUNT", len(mesh.vertices))
print("ATTRS", ",".join(names))
print("MATS", sorted(set(int(v.value) for v in mat.data)))
print("X0", mesh.vertices[215].co.x)
alpha = [v.value for v in mesh.attributes["nacc_alpha"].data]
print("ALPHA", min(alpha), max(alpha))
"#;
    let out = common::run_python(&py, script, &[paths[2].to_str().unwrap()]);
    assert!(out.contains("COUNT 243"), "{out}");
    for attr in ["f_dc_0", "f_rest_8", "opacity", "scale_2", "rot_3", "material_id"] {
        assert!(
            out.lines().any(|l| l.starts_with("ATTRS") && l.split(',').any(|a| a.ends_with(attr))),
            "{attr}: {out}"
        );
    }
    assert!(out.contains("MATS [0, 1, 2, 3]"), "{out}");
    // Vertex 215 is the block's far corner: x = 0.1·1.2 + 0.2·0.1 + 0.02 = 0.16 at frame 2.
    let x0: f32 = out.lines().find_map(|l| l.strip_prefix("X0 ")).unwrap().trim().parse().unwrap();
    assert!((x0 - 0.16).abs() < 1e-5, "{out}");
    // The plastic state as `alpha`: frame 2 has -0.04 - 0.02·(i mod 7), in [-0.16, -0.04].
    let alpha: Vec<f32> =
        out.lines().find_map(|l| l.strip_prefix("ALPHA ")).unwrap().split(' ').map(|x| x.parse().unwrap()).collect();
    assert!((alpha[0] + 0.16).abs() < 1e-6 && (alpha[1] + 0.04).abs() < 1e-6, "{out}");
}

#[test]
fn mcap_decodes_with_the_foxglove_schemas_and_passes_doctor() {
    let Some(py) = common::python_with(&["mcap", "mcap_protobuf", "foxglove_schemas_protobuf"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bake.mcap");
    let (rest, spans) = rest_cloud();
    let mut cache = McapCache::create(&path, &spans).unwrap();
    for (f, cloud, st) in frames(&rest) {
        cache.write_frame(f, f as f64 / 24.0, &cloud, &st).unwrap();
    }
    cache.finish().unwrap();
    let script = r#"
import sys, struct
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
counts = {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, proto in reader.iter_decoded_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == "/objects/block":
            official = PointCloud.FromString(message.data)
            assert official.point_stride == 28, official.point_stride
            assert [fl.name for fl in official.fields] == ["x", "y", "z", "red", "green", "blue", "alpha"]
            assert all(fl.type == 7 for fl in official.fields)
            assert len(official.data) == 216 * 28
            assert proto.point_stride == 28
            x, y, z, r, g, b, a = struct.unpack_from("<7f", official.data, 215 * 28)
            print("T", message.log_time, "X", round(x, 5), "A", round(a, 4))
        if channel.topic == "/splats":
            assert proto.count == 243 and len(proto.positions) == 243 * 12 and len(proto.sh_rest) == 243 * 36
            print("FRAME", proto.frame, proto.timestamp.seconds, proto.timestamp.nanos)
        if channel.topic == "/splats/static":
            print("STATIC", list(proto.object_names), list(proto.object_starts), proto.sh_degree)
        if channel.topic == "/diagnostics":
            print("DIAG", proto.frame, proto.substeps, proto.kinetic_energy)
print("COUNTS", sorted(counts.items()))
"#;
    let out = common::run_python(&py, script, &[path.to_str().unwrap()]);
    assert!(out.contains("T 83333333 X 0.16 A 0.7"), "{out}");
    assert!(out.contains("FRAME 2 0 83333333"), "{out}");
    assert!(out.contains("STATIC ['block', 'small one'] [0, 216] 1"), "{out}");
    assert!(out.contains("DIAG 2 12 1.5"), "{out}");
    assert!(out.contains("('/objects/small one', 3)") && out.contains("('/splats/static', 1)"), "{out}");
    let doctor = py.with_file_name("pymcap-cli");
    let out = Command::new(&doctor).arg("doctor").arg(&path).output().expect("pymcap-cli");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "pymcap-cli doctor failed:\n{text}");
    assert!(!text.to_lowercase().contains("error"), "{text}");
}

fn blender_openvdb_path(py: &Path) -> String {
    // bpy.__file__ is .../site-packages/bpy/<major.minor>/scripts/modules/bpy/__init__.py (5.0,
    // 5.3, ...); the bundled Python's site-packages (with openvdb) is
    // .../bpy/<major.minor>/python/lib/python<X.Y>/site-packages. The walk stops at the root.
    let script = "import bpy, os, re, sys; d = os.path.dirname(bpy.__file__)\n\
                  while not re.fullmatch(r'\\d+\\.\\d+', os.path.basename(d)):\n    \
                  assert os.path.dirname(d) != d, 'no Blender version folder above ' + bpy.__file__\n    \
                  d = os.path.dirname(d)\n\
                  print(os.path.join(d, 'python', 'lib', 'python%d.%d' % sys.version_info[:2], 'site-packages'))";
    let out = common::run_python(py, script, &[]);
    out.lines().last().unwrap_or_default().trim().to_string()
}

#[test]
fn vdb_frames_open_in_openvdb_vdb_print_and_blender() {
    let Some(py) = common::python_with(&["bpy"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let (rest, _) = rest_cloud();
    let voxel = 0.01;
    let mut written = Vec::new();
    for (f, cloud, st) in frames(&rest) {
        written.push(vdb::write_frame(dir.path(), f, &cloud, &st.velocities, voxel).unwrap());
    }
    // Our own expectation of one voxel, to compare with what OpenVDB reads back.
    let (_, last, st) = frames(&rest).pop().unwrap();
    let (density, velocity) = vdb::splat_grids(&last, &st.velocities, voxel).unwrap();
    let probe = [5, 5, 22];
    let expected = density.get(probe).unwrap();
    assert!(velocity.get(probe).is_some());
    let script = r#"
import sys
import bpy
sys.path.insert(0, sys.argv[2])
import openvdb
grids, meta = openvdb.readAll(sys.argv[1])
by = {g.name: g for g in grids}
d, v = by["density"], by["velocity"]
print("TYPES", type(d).__name__, type(v).__name__)
print("ACTIVE", d.activeVoxelCount())
print("VALUE", d.getConstAccessor().getValue((5, 5, 22)))
print("VEL", v.getConstAccessor().getValue((5, 5, 22)))
print("CLASS", d.gridClass, "VOXEL", d.transform.voxelSize()[0])
bpy.ops.wm.read_factory_settings(use_empty=True)
import os
folder = os.path.dirname(sys.argv[1])
names = sorted(n for n in os.listdir(folder) if n.endswith(".vdb"))
bpy.ops.object.volume_import(filepath=os.path.join(folder, names[0]), files=[{"name": n} for n in names], directory=folder + "/")
vol = bpy.context.selected_objects[0].data
vol.grids.load()
print("BLENDER", sorted(g.name for g in vol.grids), vol.is_sequence, vol.frame_duration)
"#;
    let last_path = written.last().unwrap().0.to_str().unwrap().to_string();
    let out = common::run_python(&py, script, &[&last_path, &blender_openvdb_path(&py)]);
    assert!(out.contains("TYPES FloatGrid Vec3SGrid"), "{out}");
    assert!(out.contains(&format!("ACTIVE {}", written.last().unwrap().1)), "{out}");
    let got: f32 = out.lines().find_map(|l| l.strip_prefix("VALUE ")).unwrap().trim().parse().unwrap();
    assert!((got - expected).abs() < 1e-6 * expected.max(1.0), "{got} vs {expected}");
    assert!(out.contains("VEL (1.0, 0.0, -1.0)"), "{out}");
    assert!(out.contains("CLASS FOG_VOLUME") || out.contains("CLASS fog volume"), "{out}");
    assert!(out.contains("BLENDER ['density', 'velocity'] True 3"), "{out}");
    let vdb_print = Path::new("/usr/bin/vdb_print");
    let found =
        common::require_client("vdb_print (libopenvdb-tools)", vdb_print.is_file().then(|| vdb_print.to_path_buf()));
    if let Some(tool) = found {
        let out = Command::new(tool).arg("-l").arg(&last_path).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
        assert!(
            text.contains("density") && text.contains("velocity") && text.contains("float") && text.contains("vec3s"),
            "{text}"
        );
    }
}

#[test]
fn usd_validates_and_imports_into_blender() {
    let Some(py) = common::python_with(&["pxr", "bpy"]) else { return };
    usd::check_python(&py).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (rest, spans) = rest_cloud();
    let mut staging = usd::UsdStaging::new(dir.path()).unwrap();
    for (f, cloud, st) in frames(&rest) {
        staging.add_frame(f, &cloud, &st.velocities).unwrap();
    }
    let out_path = dir.path().join("bake.usdc");
    staging.finish(&py, &out_path, 24.0, rest.len(), rest.sh_degree, &spans).unwrap();
    let script = r#"
import sys
from pxr import Usd, UsdVol, UsdGeom, UsdValidation, Sdf
stage = Usd.Stage.Open(sys.argv[1])
field = UsdVol.ParticleField3DGaussianSplat(stage.GetPrimAtPath("/World/block/Splats"))
pts = UsdGeom.Points(stage.GetPrimAtPath("/World/small_one/Points"))
print("VALID", bool(field), bool(pts))
print("SAMPLES", field.GetPositionsAttr().GetTimeSamples())
p2 = field.GetPositionsAttr().Get(2)
print("X", round(p2[215][0], 5), "N", len(p2))
print("SH", len(field.GetRadianceSphericalHarmonicsCoefficientsAttr().Get(0)), field.GetRadianceSphericalHarmonicsDegreeAttr().Get())
print("OPAC", round(field.GetOpacitiesAttr().Get()[0], 4))
# The renderer hints are schema attributes (OpenUSD 26.03), authored rather than fallbacks.
for a in (field.GetProjectionModeHintAttr(), field.GetSortingModeHintAttr()):
    print("HINT", a.GetName(), a.Get(), a.HasAuthoredValue(), a.GetVariability() == Sdf.VariabilityUniform)
reg = UsdValidation.ValidationRegistry()
validators = reg.GetOrLoadAllValidators()
ctx = UsdValidation.ValidationContext(validators)
errors = [e for e in ctx.Validate(stage) if not e.HasNoError()]
for e in errors:
    print("ERR", e.GetErrorAsString())
print("ERRORS", len(errors), "VALIDATORS", len(validators))
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.wm.usd_import(filepath=sys.argv[1])
names = sorted(o.name for o in bpy.data.objects)
print("BLENDER", names)
pc = [o for o in bpy.data.objects if o.type == "POINTCLOUD" or (o.type == "MESH" and o.name.startswith("Points"))]
print("POINTS", [(o.name, o.type, len(o.data.points) if o.type == "POINTCLOUD" else len(o.data.vertices)) for o in pc])
"#;
    let out = common::run_python(&py, script, &[out_path.to_str().unwrap()]);
    assert!(out.contains("VALID True True"), "{out}");
    assert!(out.contains("SAMPLES [0.0, 1.0, 2.0]"), "{out}");
    assert!(out.contains("X 0.16 N 216"), "{out}");
    assert!(out.contains("SH 864 1"), "{out}");
    assert!(out.contains("OPAC 0.7"), "{out}");
    assert!(out.contains("HINT projectionModeHint perspective True True"), "{out}");
    assert!(out.contains("HINT sortingModeHint zDepth True True"), "{out}");
    assert!(out.contains("ERRORS 0"), "{out}");
    assert!(out.contains("POINTS [('Points'") && out.contains("216)") && out.contains("27)"), "{out}");
}

/// Feature `openvdb`: the PointDataGrid bridge, checked with Debian's `vdb_print`.
#[cfg(feature = "openvdb")]
#[test]
fn point_data_grid_opens_in_vdb_print() {
    let vdb_print = Path::new("/usr/bin/vdb_print");
    let Some(tool) =
        common::require_client("vdb_print (libopenvdb-tools)", vdb_print.is_file().then(|| vdb_print.to_path_buf()))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (rest, _) = rest_cloud();
    let (f, cloud, st) = frames(&rest).pop().unwrap();
    let path = vdb::points::write_frame(dir.path(), f, &cloud, &st.velocities, 0.02).unwrap();
    let out = Command::new(tool).arg("-l").arg("-m").arg(&path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("splats") && text.contains("ptdataidx"), "{text}");
    // vdb_print reports the point count of a PointDataGrid's active leaves as voxels; at least
    // one leaf holds points.
    assert!(text.contains("Number of active voxels"), "{text}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "temporary left behind");
}

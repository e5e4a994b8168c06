"""splatbake for Blender: mark sources and colliders, export the scene TOML, bake with the
splatbake binary in the background, and import its caches (PLY splat sequence, VDB, USD, images).
On Blender 5.3+ splats are Blender's native Gaussian splats both ways (`native.py`).

Works installed either way: as a legacy add-on (`bl_info`, Preferences > Add-ons > Install) on
Blender 4.2+ and 5.x, or as an extension (`blender_manifest.toml`)."""

bl_info = {
    "name": "splatbake",
    "author": "splatbake developers",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "3D View > Sidebar > splatbake",
    "description": "Set up, bake and import CD-MPM Gaussian-splat simulations",
    "category": "Physics",
}

import bpy  # noqa: E402

from . import bake, cache_import, export, panel, prefs, props  # noqa: E402

_CLASSES = prefs.classes + props.classes + export.classes + bake.classes + cache_import.classes + panel.classes


def _menu_import(self, context):
    self.layout.operator("splatbake.import_cache", text="splatbake cache (folder)")
    self.layout.operator("splatbake.import_splat", text="Gaussian splat (.ply, splatbake)")


def _menu_export(self, context):
    self.layout.operator("splatbake.export_splats", text="Gaussian splats (.ply/.spz/.glb, splatbake)")


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    props.register_properties()
    cache_import.register_handlers()
    bpy.types.TOPBAR_MT_file_import.append(_menu_import)
    bpy.types.TOPBAR_MT_file_export.append(_menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(_menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(_menu_import)
    cache_import.unregister_handlers()
    props.unregister_properties()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)

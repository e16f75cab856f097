"""Scenes as plain data (:class:`wpt.scene.spec.SceneSpec`: numpy arrays and tuples, no Warp): the
default roughness ladder (:mod:`~wpt.scene.ladder`), TOML scene files (:mod:`~wpt.scene.files`),
meshes (:mod:`~wpt.scene.meshes`), the checks of user values (:mod:`~wpt.scene.validate`), the
camera's rays (:mod:`~wpt.scene.camera`) and derived scenes (:mod:`~wpt.scene.transforms`). The
names used most are importable from here: ``wpt.scene.default_ladder``, ``load_scene``,
``with_resolution``.

Geometry conventions (the renderer relies on them):

* world space is right-handed with +y up; the default camera looks along -z, so +x is to the
  right of the image;
* vertices and normals are ``float32`` arrays of shape (V, 3), faces ``int32`` of shape (F, 3);
* a triangle's geometric normal follows the right-hand rule on its winding;
* icosphere normals are the analytic ``v / |v|`` of the unit icosphere (exact, not averaged);
  meshes loaded from files get area-weighted vertex normals accumulated from face normals
  (``np.add.at``), because trimesh drops normals stored in files;
* anisotropic materials' alpha_x runs along the objects' tangents: spheres axis x (p - c) (growing
  azimuth about ``tangent_axis``, +y by default), planes their u axis, meshes dp/du of their uvs
  where the file has them, else the sphere rule about the bounding box's centre.
"""

from wpt.scene.files import (  # noqa: F401
    CAMERA_DEFAULTS,
    is_ladder_file,
    load_scene,
    read_toml,
)
from wpt.scene.ladder import (  # noqa: F401
    GROUND_ALBEDO,
    GROUND_SIZE,
    LADDER_ENV,
    LADDER_FOV_DEG,
    LADDER_LIGHT_CENTER,
    LADDER_LIGHT_RADIANCE,
    LADDER_LIGHT_SIZE,
    PLASTIC_BASE,
    PLASTIC_COAT_IOR,
    ROW_HEIGHT_PX,
    ROW_SPACING,
    RUNG_WIDTH_PX,
    SPHERE_SPACING,
    default_ladder,
    ladder_camera,
    ladder_camera_distance,
    ladder_material,
    ladder_row_materials,
    sphere_centers,
)
from wpt.scene.meshes import (  # noqa: F401
    ICOSPHERE_SUBDIVISIONS,
    icosphere,
    load_mesh,
    plane_tangents,
    quad,
    quad_frame,
    radial_tangents,
    uv_tangents,
    vertex_normals,
)
from wpt.scene.transforms import spec_digest, with_render_settings, with_resolution  # noqa: F401
from wpt.scene.validate import (  # noqa: F401
    DEFAULT_ROUGHNESS,
    LADDER_MATERIALS,
    MAX_SEED,
    ROW_KINDS,
    check_ladder_material,
    check_masking,
    check_ndf,
    check_roughness,
    check_rows,
    check_seed,
    check_spp,
    masking_names,
    ndf_names,
    parse_anisotropy,
    parse_roughness,
    resolve_sampler,
)

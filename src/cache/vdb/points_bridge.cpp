// splatbake's bridge to the system OpenVDB (feature `openvdb`): writes the splats of one frame as
// a PointDataGrid (for Houdini and other VDB point consumers). Positions are the point
// positions; attributes: `scale` (vec3f, linear), `orient` (quaternion), `opacity` (float),
// `Cd` (vec3f base colour), `v` (vec3f velocity), `material_id` (int32).
// C ABI so Rust calls it without bindgen; every exception becomes an error message.
#include <openvdb/openvdb.h>
#include <openvdb/points/PointAttribute.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointDataGrid.h>
#include <openvdb/tools/PointIndexGrid.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <exception>
#include <fstream>
#include <ios>
#include <string>
#include <vector>

namespace {

void set_error(char* err, size_t err_len, const std::string& message) {
    if (err == nullptr || err_len == 0) return;
    std::strncpy(err, message.c_str(), err_len - 1);
    err[err_len - 1] = '\0';
}

// io::File::write ignores a failing stream: on a full disk it leaves a truncated file and
// reports success. This writes the same archive through a stream that throws on any failed
// write or close, so the caller keeps the temporary out of place and says why.
class CheckedFile : public openvdb::io::File {
public:
    using openvdb::io::File::File;
    void write_checked(const openvdb::GridCPtrVec& grids) const {
        std::ofstream os;
        os.exceptions(std::ios_base::failbit | std::ios_base::badbit);
        os.open(filename().c_str(), std::ios_base::out | std::ios_base::binary | std::ios_base::trunc);
        openvdb::io::Archive::write(os, grids, /*seekable=*/true, openvdb::MetaMap());
        os.close();
    }
};

template <typename T, typename Src, typename Make>
std::vector<T> gather(size_t n, const Src* src, Make make) {
    std::vector<T> out;
    out.reserve(n);
    for (size_t i = 0; i < n; ++i) out.push_back(make(src, i));
    return out;
}

template <typename T>
void add_attribute(openvdb::points::PointDataGrid& grid, const openvdb::tools::PointIndexGrid& index,
                   const char* name, const std::vector<T>& values) {
    using namespace openvdb;
    points::appendAttribute<T>(grid.tree(), name);
    points::PointAttributeVector<T> wrapper(values);
    points::populateAttribute<points::PointDataTree, tools::PointIndexTree, points::PointAttributeVector<T>>(
        grid.tree(), index.tree(), name, wrapper);
}

}  // namespace

extern "C" int splatbake_write_point_vdb(const char* path, size_t n, const float* positions, const float* scales,
                                         const float* rotations_wxyz, const float* opacities, const float* colors,
                                         const float* velocities, const uint32_t* material_ids, float voxel_size,
                                         char* err, size_t err_len) {
    try {
        using namespace openvdb;
        openvdb::initialize();
        auto vec3 = [](const float* a, size_t i) { return Vec3f(a[3 * i], a[3 * i + 1], a[3 * i + 2]); };
        std::vector<Vec3f> pos = gather<Vec3f>(n, positions, vec3);
        points::PointAttributeVector<Vec3f> pos_wrapper(pos);
        math::Transform::Ptr transform = math::Transform::createLinearTransform(voxel_size);
        tools::PointIndexGrid::Ptr index = tools::createPointIndexGrid<tools::PointIndexGrid>(pos_wrapper, *transform);
        points::PointDataGrid::Ptr grid =
            points::createPointDataGrid<points::NullCodec, points::PointDataGrid>(*index, pos_wrapper, *transform);
        grid->setName("splats");
        add_attribute(*grid, *index, "scale", gather<Vec3f>(n, scales, vec3));
        add_attribute(*grid, *index, "orient", gather<math::Quats>(n, rotations_wxyz, [](const float* q, size_t i) {
                          // math::Quat takes (x, y, z, w).
                          return math::Quats(q[4 * i + 1], q[4 * i + 2], q[4 * i + 3], q[4 * i]);
                      }));
        add_attribute(*grid, *index, "opacity",
                      gather<float>(n, opacities, [](const float* a, size_t i) { return a[i]; }));
        add_attribute(*grid, *index, "Cd", gather<Vec3f>(n, colors, vec3));
        add_attribute(*grid, *index, "v", gather<Vec3f>(n, velocities, vec3));
        add_attribute(*grid, *index, "material_id", gather<int32_t>(n, material_ids, [](const uint32_t* a, size_t i) {
                          return static_cast<int32_t>(a[i]);
                      }));
        errno = 0;
        try {
            CheckedFile(path).write_checked(GridCPtrVec{grid});
        } catch (const std::ios_base::failure&) {
            int code = errno;
            set_error(err, err_len, std::string("writing ") + path + ": " +
                                        (code != 0 ? std::strerror(code) : "the stream failed"));
            return 1;
        }
        return 0;
    } catch (const std::exception& e) {
        set_error(err, err_len, e.what());
        return 1;
    } catch (...) {
        set_error(err, err_len, "unknown C++ exception");
        return 1;
    }
}

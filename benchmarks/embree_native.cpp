// Native Embree single-ray throughput on one ray batch: the ceiling bench_raycast.py compares with.
//
//   embree_native MESH RAYS MODE THREADS ROUNDS OUT
//
// MESH: uint32 nv, uint32 nf, float32 vertices (nv x 3), uint32 faces (nf x 3).
// RAYS: uint32 n, float32 origins (n x 3), directions (n x 3), tmax (n).
// MODE: "closest" (rtcIntersect1; OUT gets the int32 primitive id, -1 for a miss) or "occluded"
// (rtcOccluded1; OUT gets int32 1 for occluded, 0 for free). THREADS: 1, or that many threads on
// contiguous parts of the batch (as bench_raycast does for wpt and Warp). Prints one line per
// round: the seconds of the ray loop alone (scene build and file reading are not timed).
// Built by bench_raycast.py with g++ -O3 -march=native against Debian's libembree-dev (Embree 3).
#include <embree3/rtcore.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <thread>
#include <vector>

static void read_exact(FILE* f, void* p, size_t n, const char* what) {
    if (fread(p, 1, n, f) != n) {
        fprintf(stderr, "embree_native: short read of %s\n", what);
        exit(2);
    }
}

int main(int argc, char** argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: embree_native MESH RAYS closest|occluded THREADS ROUNDS OUT\n");
        return 2;
    }
    const bool closest = strcmp(argv[3], "closest") == 0;
    const int threads = atoi(argv[4]);
    const int rounds = atoi(argv[5]);

    FILE* fm = fopen(argv[1], "rb");
    if (!fm) { fprintf(stderr, "embree_native: cannot open %s\n", argv[1]); return 2; }
    uint32_t nv = 0, nf = 0;
    read_exact(fm, &nv, 4, "vertex count");
    read_exact(fm, &nf, 4, "face count");
    std::vector<float> V(3 * size_t(nv));
    std::vector<uint32_t> F(3 * size_t(nf));
    read_exact(fm, V.data(), V.size() * 4, "vertices");
    read_exact(fm, F.data(), F.size() * 4, "faces");
    fclose(fm);

    FILE* fr = fopen(argv[2], "rb");
    if (!fr) { fprintf(stderr, "embree_native: cannot open %s\n", argv[2]); return 2; }
    uint32_t n = 0;
    read_exact(fr, &n, 4, "ray count");
    std::vector<float> O(3 * size_t(n)), D(3 * size_t(n)), T(n);
    read_exact(fr, O.data(), O.size() * 4, "origins");
    read_exact(fr, D.data(), D.size() * 4, "directions");
    read_exact(fr, T.data(), T.size() * 4, "tmax");
    fclose(fr);

    RTCDevice dev = rtcNewDevice(nullptr);
    RTCScene scene = rtcNewScene(dev);
    RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
    float* vb = (float*)rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), nv);
    memcpy(vb, V.data(), V.size() * 4);
    uint32_t* ib = (uint32_t*)rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(uint32_t), nf);
    memcpy(ib, F.data(), F.size() * 4);
    rtcCommitGeometry(g);
    rtcAttachGeometry(scene, g);
    rtcReleaseGeometry(g);
    rtcCommitScene(scene);

    std::vector<int32_t> res(n);
    auto work = [&](size_t a, size_t b) {
        RTCIntersectContext ctx;
        rtcInitIntersectContext(&ctx);
        for (size_t i = a; i < b; ++i) {
            if (closest) {
                RTCRayHit rh;
                rh.ray.org_x = O[3 * i]; rh.ray.org_y = O[3 * i + 1]; rh.ray.org_z = O[3 * i + 2];
                rh.ray.dir_x = D[3 * i]; rh.ray.dir_y = D[3 * i + 1]; rh.ray.dir_z = D[3 * i + 2];
                rh.ray.tnear = 0.0f; rh.ray.tfar = T[i]; rh.ray.time = 0.0f;
                rh.ray.mask = 0xFFFFFFFFu; rh.ray.id = 0; rh.ray.flags = 0;
                rh.hit.geomID = RTC_INVALID_GEOMETRY_ID; rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
                rtcIntersect1(scene, &ctx, &rh);
                res[i] = rh.hit.geomID == RTC_INVALID_GEOMETRY_ID ? -1 : int32_t(rh.hit.primID);
            } else {
                RTCRay r;
                r.org_x = O[3 * i]; r.org_y = O[3 * i + 1]; r.org_z = O[3 * i + 2];
                r.dir_x = D[3 * i]; r.dir_y = D[3 * i + 1]; r.dir_z = D[3 * i + 2];
                r.tnear = 0.0f; r.tfar = T[i]; r.time = 0.0f;
                r.mask = 0xFFFFFFFFu; r.id = 0; r.flags = 0;
                rtcOccluded1(scene, &ctx, &r);
                res[i] = r.tfar < 0.0f ? 1 : 0;  // Embree sets tfar to -inf when occluded
            }
        }
    };
    for (int k = 0; k < rounds; ++k) {
        auto t0 = std::chrono::steady_clock::now();
        if (threads <= 1) {
            work(0, n);
        } else {
            std::vector<std::thread> pool;
            for (int t = 0; t < threads; ++t)
                pool.emplace_back(work, size_t(n) * t / threads, size_t(n) * (t + 1) / threads);
            for (auto& th : pool) th.join();
        }
        auto t1 = std::chrono::steady_clock::now();
        printf("%.9f\n", std::chrono::duration<double>(t1 - t0).count());
    }
    FILE* fo = fopen(argv[6], "wb");
    if (!fo) { fprintf(stderr, "embree_native: cannot write %s\n", argv[6]); return 2; }
    fwrite(res.data(), 4, res.size(), fo);
    fclose(fo);
    rtcReleaseScene(scene);
    rtcReleaseDevice(dev);
    return 0;
}

// Shadow rays on Embree 3 (Debian's libembree-dev), for `pinhole bench --embree-occluded`: the
// CPU yardstick for pinhole's any-hit query. Reads an OBJ mesh and a file of rays (7 little-endian
// f32 each: origin xyz, direction xyz, t_max: the shadow rays pinhole's kernel casts, written by
// the bench), answers each with rtcOccluded1 (any hit in (0, t_max)), and prints one line of
// figures. The rays are cast `--repeat` times on `--threads` threads; the best time is reported.
//
// Build: g++ -O3 -march=native -std=c++17 tools/embree_occluded.cpp -lembree3 -lpthread -o embree_occluded
// Use:   embree_occluded MESH.obj RAYS.f32 [--threads N] [--repeat N] [--blocked OUT.u8]
#include <embree3/rtcore.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

static void load_obj(const char* path, std::vector<float>& v, std::vector<unsigned>& f) {
  std::ifstream in(path);
  if (!in) { std::fprintf(stderr, "cannot open %s\n", path); std::exit(2); }
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream s(line);
    std::string tag;
    s >> tag;
    if (tag == "v") {
      float x, y, z; s >> x >> y >> z; v.push_back(x); v.push_back(y); v.push_back(z);
    } else if (tag == "f") {
      std::vector<long> idx; std::string tok;
      while (s >> tok) {
        long i = std::strtol(tok.c_str(), nullptr, 10);
        idx.push_back(i < 0 ? (long)(v.size() / 3) + i : i - 1);
      }
      for (size_t k = 1; k + 1 < idx.size(); ++k) {  // fan-triangulate polygons
        f.push_back((unsigned)idx[0]); f.push_back((unsigned)idx[k]); f.push_back((unsigned)idx[k + 1]);
      }
    }
  }
}

int main(int argc, char** argv) {
  if (argc < 3) { std::fprintf(stderr, "usage: embree_occluded MESH.obj RAYS.f32 [--threads N] [--repeat N] [--blocked OUT.u8]\n"); return 2; }
  int threads = 2, repeat = 5;
  const char* blocked_out = nullptr;
  for (int i = 3; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--repeat") && i + 1 < argc) repeat = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--blocked") && i + 1 < argc) blocked_out = argv[++i];
    else { std::fprintf(stderr, "unknown flag %s\n", argv[i]); return 2; }
  }
  std::vector<float> verts; std::vector<unsigned> tris;
  load_obj(argv[1], verts, tris);
  std::ifstream rb(argv[2], std::ios::binary | std::ios::ate);
  if (!rb) { std::fprintf(stderr, "cannot open %s\n", argv[2]); return 2; }
  size_t bytes = (size_t)rb.tellg(); rb.seekg(0);
  if (bytes % 28 != 0) { std::fprintf(stderr, "%s: %zu bytes is not a whole number of 28-byte rays\n", argv[2], bytes); return 2; }
  std::vector<float> rays(bytes / 4);
  rb.read((char*)rays.data(), (std::streamsize)bytes);
  size_t n = bytes / 28;

  char cfg[64]; std::snprintf(cfg, sizeof cfg, "threads=%d", threads);
  RTCDevice dev = rtcNewDevice(cfg);
  auto t0 = std::chrono::steady_clock::now();
  RTCScene scene = rtcNewScene(dev);
  rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_HIGH);
  RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
  float* vb = (float*)rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), verts.size() / 3);
  std::memcpy(vb, verts.data(), verts.size() * sizeof(float));
  unsigned* ib = (unsigned*)rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), tris.size() / 3);
  std::memcpy(ib, tris.data(), tris.size() * sizeof(unsigned));
  rtcCommitGeometry(g); rtcAttachGeometry(scene, g); rtcReleaseGeometry(g);
  rtcCommitScene(scene);
  double build_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  std::vector<unsigned char> blocked(n);
  auto cast = [&](size_t i0, size_t i1) {
    RTCIntersectContext ctx; rtcInitIntersectContext(&ctx);
    for (size_t i = i0; i < i1; ++i) {
      const float* r = &rays[i * 7];
      RTCRay ray{};
      ray.org_x = r[0]; ray.org_y = r[1]; ray.org_z = r[2];
      ray.dir_x = r[3]; ray.dir_y = r[4]; ray.dir_z = r[5];
      ray.tnear = 0; ray.tfar = r[6]; ray.mask = ~0u; ray.flags = 0; ray.time = 0;
      rtcOccluded1(scene, &ctx, &ray);
      blocked[i] = ray.tfar < 0;  // Embree sets tfar to -inf on a hit
    }
  };
  double best = 1e30;
  for (int rep = 0; rep < std::max(1, repeat); ++rep) {
    auto s = std::chrono::steady_clock::now();
    std::vector<std::thread> pool;
    // Interleaved chunks of 4096 rays, so that every thread sees rays from the whole frame.
    const size_t chunk = 4096;
    for (int k = 0; k < threads; ++k) pool.emplace_back([&, k] {
      for (size_t i = (size_t)k * chunk; i < n; i += (size_t)threads * chunk) cast(i, std::min(n, i + chunk));
    });
    for (auto& th : pool) th.join();
    best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - s).count());
  }
  size_t nb = 0; for (unsigned char b : blocked) nb += b;
  std::printf("embree3 occluded tris=%zu build_s=%.4f threads=%d rays=%zu blocked=%zu best_s=%.5f mrays_per_s=%.2f\n",
              tris.size() / 3, build_s, threads, n, nb, best, n / best / 1e6);
  if (blocked_out) { std::ofstream o(blocked_out, std::ios::binary); o.write((const char*)blocked.data(), blocked.size()); }
  rtcReleaseScene(scene); rtcReleaseDevice(dev);
  return 0;
}

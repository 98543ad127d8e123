// The tuned work-group table: the file format (host/tuning.hpp), a Context loading it, bad
// files giving an Error that names the file and line, and explicit sizes winning over it.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>

#include "host/context_impl.hpp"
#include "host/tuning.hpp"
#include "lib/oracle.hpp"
#include "tests/support/test_context.hpp"

namespace clbvh {
namespace {

using detail::kRuntimeLocal;

using test::message_of;

std::string temp_file(const std::string& name, const std::string& text) {
  const auto dir = std::filesystem::temp_directory_path() / "clbvh-tune-test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / name).string();
  std::ofstream(path, std::ios::binary | std::ios::trunc) << text;
  return path;
}

TEST(Tuning, FormatAndParseRoundTrip) {
  detail::TuningTable t;
  t.device = "Some Device 9000";
  t.sizes["apetrei_build"] = 128;
  t.sizes["traverse_stack_closest"] = kRuntimeLocal;
  t.sizes["radix_sort_pass"] = 4;
  const std::string text = detail::format_tuning(t, "a comment\nover two lines");
  const auto back = detail::parse_tuning(text, "x.tune", "Some Device 9000", 4096);
  EXPECT_EQ(back.device, t.device);
  EXPECT_EQ(back.sizes, t.sizes);
}

TEST(Tuning, CommentsBlankLinesAndUnknownKeysAreFine) {
  const auto t = detail::parse_tuning(
      "# header\n\ndevice  Dev A \r\n  apetrei_build 64  # trailing comment\nsome_future_kernel "
      "8\n",
      "f.tune", "Dev A", 1024);
  ASSERT_EQ(t.sizes.size(), 2u);
  EXPECT_EQ(t.sizes.at("apetrei_build"), 64u);
  EXPECT_EQ(t.sizes.at("some_future_kernel"), 8u);
}

TEST(Tuning, MalformedFilesNameTheFileAndLine) {
  struct Case {
    const char* text;
    const char* expect;
  } const cases[] = {
      {"device D\napetrei_build 0\n", "f.tune:2: size '0' of 'apetrei_build'"},
      {"device D\napetrei_build -4\n", "f.tune:2: size '-4'"},
      {"device D\napetrei_build 6x\n", "f.tune:2: size '6x'"},
      {"device D\n\napetrei_build\n", "f.tune:3: 'apetrei_build' has no size"},
      {"device D\napetrei_build 8 16\n", "f.tune:2: extra words"},
      {"device D\napetrei_build 8\napetrei_build 16\n", "f.tune:3: 'apetrei_build' is given twice"},
      {"device D\napetrei_build 2048\n", "f.tune:2: size 2048 of 'apetrei_build' exceeds"},
      {"apetrei_build 8\ndevice D\n", "f.tune:1: an entry before the device line"},
      {"device Other GPU\n",
       "f.tune:1: tuned for device 'Other GPU', but this context runs on 'D'"},
      {"device D\ndevice D\n", "f.tune:2: a second device line"},
      {"# nothing\n", "f.tune: no device line"},
      {"", "f.tune: no device line"},
  };
  for (const Case& c : cases) {
    const std::string msg = message_of([&] { detail::parse_tuning(c.text, "f.tune", "D", 1024); });
    EXPECT_NE(msg.find(c.expect), std::string::npos) << "input: " << c.text << "\nmessage: " << msg;
  }
}

TEST(Tuning, DefaultPathFollowsTheEnvironment) {
  const char* old_file = std::getenv("CLBVH_TUNING_FILE");
  const char* old_xdg = std::getenv("XDG_CACHE_HOME");
  const std::string keep_file = old_file ? old_file : "", keep_xdg = old_xdg ? old_xdg : "";
  unsetenv("CLBVH_TUNING_FILE");
  setenv("XDG_CACHE_HOME", "/tmp/xdg", 1);
  EXPECT_EQ(detail::default_tuning_path("pthread-haswell-AMD EPYC"),
            "/tmp/xdg/clbvh/pthread-haswell-AMD_EPYC.tune");
  setenv("CLBVH_TUNING_FILE", "/somewhere/t.tune", 1);
  EXPECT_EQ(detail::default_tuning_path("x"), "/somewhere/t.tune");
  if (old_file) {
    setenv("CLBVH_TUNING_FILE", keep_file.c_str(), 1);
  } else {
    unsetenv("CLBVH_TUNING_FILE");
  }
  if (old_xdg) {
    setenv("XDG_CACHE_HOME", keep_xdg.c_str(), 1);
  } else {
    unsetenv("XDG_CACHE_HOME");
  }
}

TEST(Tuning, ContextLoadsTheFileAndAMissingOneMeansDefaults) {
  const std::string device = test::test_context().device_name();
  const std::string path = temp_file("good.tune", "device " + device +
                                                      "\napetrei_build null\n"
                                                      "traverse_stack_closest 8\n");
  ContextOptions o;
  o.tuning_file = path;
  Context c(o);
  EXPECT_TRUE(c.impl().tuning_loaded());
  EXPECT_EQ(c.impl().tuning_path(), path);
  EXPECT_EQ(c.impl().tuning().sizes.size(), 2u);
  EXPECT_NE(c.describe().find("2 from " + path), std::string::npos) << c.describe();

  ContextOptions missing;
  missing.tuning_file = path + ".not-there";
  Context d(missing);
  EXPECT_FALSE(d.impl().tuning_loaded());
  EXPECT_TRUE(d.impl().tuning().sizes.empty());

  ContextOptions off;
  off.tuning_file = path;
  off.use_tuning = false;
  Context e(off);
  EXPECT_FALSE(e.impl().tuning_loaded());
  EXPECT_TRUE(e.impl().tuning().sizes.empty());
}

TEST(Tuning, ABadFileMakesTheContextFailNamingFileAndLine) {
  const std::string device = test::test_context().device_name();
  const std::string path =
      temp_file("bad.tune", "device " + device + "\napetrei_build 64\ntraverse_bk_any lots\n");
  ContextOptions o;
  o.tuning_file = path;
  const std::string msg = message_of([&] { Context c(o); });
  EXPECT_NE(msg.find(path + ":3: size 'lots' of 'traverse_bk_any'"), std::string::npos) << msg;

  const std::string other = temp_file("other.tune", "device Not This Device\n");
  o.tuning_file = other;
  const std::string msg2 = message_of([&] { Context c(o); });
  EXPECT_NE(msg2.find(other + ":1: tuned for device 'Not This Device'"), std::string::npos) << msg2;
}

// The tuned sizes reach the launches, explicit sizes win, and the answers do not change.
TEST(Tuning, TunedSizesReachTheLaunchesAndExplicitSizesWin) {
  const std::string device = test::test_context().device_name();
  const std::string path = temp_file("launch.tune", "device " + device +
                                                        "\napetrei_build 1\n"
                                                        "morton_codes30 null\n"
                                                        "traverse_stack_closest 8\n"
                                                        "traverse_bk_closest null\n"
                                                        "radix_sort_pass 2\n");
  ContextOptions o;
  o.tuning_file = path;
  Context c(o);
  auto& impl = c.impl();
  // 81,920 triangles: enough for the sort's passes (below 2^15 pairs one work-item sorts).
  const Mesh mesh = scenes::icosphere(6);
  std::vector<Ray> rays;
  for (int i = 0; i < 300; ++i) {
    const float a = 0.02f * static_cast<float>(i);
    rays.push_back(Ray{glm::vec3(3.0f * std::cos(a), 0.3f, 3.0f * std::sin(a)), 0.0f,
                       glm::vec3(-std::cos(a), -0.1f, -std::sin(a)), INFINITY});
  }
  BuildOptions bo;
  bo.builder = Builder::Apetrei;
  bo.morton_bits = MortonBits::Bits30;
  bo.width = 2;  // the binary tree: its traversal kernels are the tuned ones looked up below
  impl.record_kernel_times(true);
  impl.kernel_times();
  Bvh bvh = build(c, mesh, bo);
  auto times = impl.kernel_times();
  // The code kernel's form follows the kernel shape; the tuning key is the same.
  const bool cpu = c.kernel_shape() == KernelShape::Cpu;
  const std::string codes30 = cpu ? "morton_codes30_lanes" : "morton_codes30";
  EXPECT_EQ(times.at("apetrei_build").local, 1u);
  EXPECT_EQ(times.at(codes30).local, kRuntimeLocal);
  EXPECT_EQ(times.at("radix_sort_cpu_count32").local,
            cpu ? 2u : times.at("radix_sort_cpu_count32").local);

  bo.local_size = 32;  // explicit: wins over the table
  Bvh explicit_bvh = build(c, mesh, bo);
  times = impl.kernel_times();
  EXPECT_EQ(times.at("apetrei_build").local, 32u);
  EXPECT_EQ(times.at(codes30).local, 32u);

  TraceOptions stack;
  stack.traversal = Traversal::Stack;
  const auto hits = trace(c, bvh, rays, stack);
  EXPECT_EQ(impl.kernel_times().at("traverse_stack_closest").local, 8u);
  stack.local_size = 16;
  const auto hits16 = trace(c, bvh, rays, stack);
  EXPECT_EQ(impl.kernel_times().at("traverse_stack_closest").local, 16u);
  TraceOptions bk;
  bk.traversal = Traversal::Stackless;
  const auto hits_bk = trace(c, bvh, rays, bk);
  if (!bvh.stats().stackless.fallback) {
    EXPECT_EQ(impl.kernel_times().at("traverse_bk_closest").local, kRuntimeLocal);
  }
  impl.record_kernel_times(false);

  // Same answers as the brute-force oracle whatever the sizes.
  const auto want = ref::trace_brute(mesh, rays);
  std::size_t hit_count = 0;
  for (std::size_t i = 0; i < rays.size(); ++i) {
    EXPECT_EQ(hits[i].prim, want[i].prim) << i;
    EXPECT_EQ(hits16[i].prim, want[i].prim) << i;
    EXPECT_EQ(hits_bk[i].prim, want[i].prim) << i;
    hit_count += want[i].prim != kMiss;
  }
  EXPECT_GT(hit_count, 100u);
}

TEST(Tuning, TunedSizesAreLoweredToTheKernelLimit) {
  auto& impl = test::test_context().impl();
  cl::Kernel& k = impl.kernel("build/morton.cl", "morton_codes30");
  const std::size_t max = k.getWorkGroupInfo<CL_KERNEL_WORK_GROUP_SIZE>(impl.device());
  const detail::TuningTable saved = impl.tuning();
  impl.set_local_size("morton_codes30", max * 2);
  EXPECT_EQ(impl.local_size(k, "morton_codes30", 7), max);
  impl.set_local_size("morton_codes30", kRuntimeLocal);
  EXPECT_EQ(impl.local_size(k, "morton_codes30", 7, true), kRuntimeLocal);
  EXPECT_EQ(impl.local_size(k, "morton_codes30", 7, false), 7u) << "NULL only where allowed";
  impl.erase_local_size("morton_codes30");
  EXPECT_EQ(impl.local_size(k, "morton_codes30", 7), 7u);
  impl.clear_local_sizes();
  for (const auto& [key, size] : saved.sizes) impl.set_local_size(key, size);
}

}  // namespace
}  // namespace clbvh

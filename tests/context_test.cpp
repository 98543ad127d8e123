// Device choice, kernel build failures, launch failures and allocation limits: each a clear
// clbvh::Error, and the library still usable afterwards.
#include <gtest/gtest.h>

#include <cstdlib>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"
#include "host/stages.hpp"
#include "lib/trace.hpp"
#include "lib/workspace.hpp"
#include "tests/support/test_context.hpp"

namespace clbvh {
namespace {

using test::message_of;

TEST(Context, ErrorCodesHaveNames) {
  EXPECT_EQ(detail::error_name(-5), "CL_OUT_OF_RESOURCES");
  EXPECT_EQ(detail::error_name(-54), "CL_INVALID_WORK_GROUP_SIZE");
  EXPECT_EQ(detail::error_name(-11), "CL_BUILD_PROGRAM_FAILURE");
  EXPECT_EQ(detail::error_name(-1001), "CL_PLATFORM_NOT_FOUND_KHR");
  EXPECT_EQ(detail::error_name(12345), "unknown OpenCL error");
}

TEST(Context, SelectorMatchingNoDeviceIsAClearError) {
  ContextOptions o;
  o.device = "no-such-device-anywhere";
  const std::string msg = message_of([&] { Context c(o); });
  EXPECT_NE(msg.find("matches no OpenCL device"), std::string::npos) << msg;
  EXPECT_NE(msg.find(test::test_context().device_name()), std::string::npos)
      << "the message lists the devices found: " << msg;
}

TEST(Context, SelectorsByTypeAndName) {
  const Context& any = test::test_context();
  ContextOptions by_name;
  by_name.device = any.device_name().substr(0, 5);
  EXPECT_EQ(Context(by_name).device_name(), any.device_name());
  ContextOptions by_type;
  by_type.device = any.device_type() == DeviceType::Gpu ? "GPU" : "cpu";
  EXPECT_EQ(Context(by_type).device_type(), any.device_type());
  EXPECT_NE(Context(by_type).selection_reason().find("ContextOptions::device"), std::string::npos);
}

TEST(Context, DescribeNamesTheDeviceAndItsLimits) {
  const std::string text = test::test_context().describe();
  EXPECT_NE(text.find(test::test_context().device_name()), std::string::npos);
  EXPECT_NE(text.find("max allocation"), std::string::npos);
  EXPECT_NE(text.find("-cl-std=CL1.2"), std::string::npos);
  EXPECT_EQ(text.find("fast-relaxed"), std::string::npos);
  const std::string all = describe_platforms();
  EXPECT_NE(all.find("a default Context chooses"), std::string::npos) << all;
}

TEST(Context, KernelBuildFailureCarriesTheBuildLog) {
  // A bad define breaks every program: the error names the file, the device and the log.
  ContextOptions o;
  o.build_options = "-Dload_vertex=(";
  Context broken(o);
  const std::string msg = message_of([&] { build(broken, scenes::random_soup(10, 1)); });
  EXPECT_NE(msg.find("building kernels/build/bounds.cl"), std::string::npos) << msg;
  EXPECT_NE(msg.find("CL_BUILD_PROGRAM_FAILURE"), std::string::npos) << msg;
  EXPECT_NE(msg.find("build log"), std::string::npos) << msg;
  EXPECT_NE(msg.find("build/bounds.cl:"), std::string::npos) << "the log names file:line: " << msg;
  // Other contexts are unaffected.
  EXPECT_EQ(build(test::test_context(), scenes::random_soup(10, 1)).stats().leaves > 0, true);
}

TEST(Context, AbsurdWorkGroupSizeIsAClearErrorAndTheContextStaysUsable) {
  auto& ctx = test::test_context().impl();
  const std::size_t device_max = ctx.limits().max_work_group;
  // Above the device's limit: refused before any work, naming the option and the limit.
  // Above one kernel's limit only (oibvh_build's on PoCL, whose private arrays fill the worker
  // stack): refused at that kernel's launch, naming the kernel too. Both leave the context as
  // it was.
  struct Case {
    Builder builder;
    std::size_t local;
    const char* names;  // in the message
  } const cases[] = {{Builder::Apetrei, std::size_t{1} << 30, "CL_DEVICE_MAX_WORK_GROUP_SIZE"},
                     {Builder::Implicit, device_max, "kernel oibvh_build"}};
  for (const Case& c : cases) {
    BuildOptions o;
    o.builder = c.builder;
    o.local_size = c.local;
    try {
      const Bvh bvh = build(test::test_context(), scenes::random_soup(100, 1), o);
      // Only where oibvh_build runs the device's largest group (not on PoCL's CPU device).
      EXPECT_NE(c.builder, Builder::Implicit) << "builds at " << c.local;
      EXPECT_GE(ctx.launch_limit(ctx.kernel("build/oibvh.cl", "oibvh_build")).max_local, c.local);
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_EQ(e.kind, ErrorKind::DeviceLimit) << msg;
      EXPECT_EQ(e.option, "BuildOptions::local_size") << msg;
      EXPECT_EQ(e.value, std::to_string(c.local)) << msg;
      ASSERT_FALSE(e.limit.empty()) << msg;
      EXPECT_LT(std::stoull(e.limit), c.local) << msg;
      EXPECT_NE(msg.find(c.names), std::string::npos) << msg;
      EXPECT_NE(msg.find("BuildOptions::local_size"), std::string::npos) << msg;
    }
    ctx.finish("after a failed launch");
    EXPECT_GT(build(test::test_context(), scenes::random_soup(100, 1)).stats().leaves, 0u);
  }
}

TEST(Context, AllocationsBeyondTheLimitAreRefusedBeforeTheCall) {
  ContextOptions o;
  o.max_alloc_bytes = 1 << 20;
  Context small(o);
  detail::Buffer b;
  const std::string msg =
      message_of([&] { small.impl().ensure(b, (1 << 20) + 1, "a test buffer"); });
  EXPECT_NE(msg.find("exceeds"), std::string::npos) << msg;
  EXPECT_NE(msg.find("a test buffer"), std::string::npos) << msg;
  EXPECT_EQ(b.capacity, 0u);
  small.impl().ensure(b, 1 << 20, "a test buffer");
  EXPECT_EQ(b.capacity, std::size_t{1} << 20);
}

TEST(Context, BuffersAreReusedAcrossBuilds) {
  auto& ctx = test::test_context().impl();
  build(test::test_context(), scenes::random_soup(5000, 1));
  const cl_mem before = detail::workspace(ctx).bounds.partials.mem();
  build(test::test_context(), scenes::random_soup(4000, 2));
  EXPECT_EQ(detail::workspace(ctx).bounds.partials.mem(), before);
}

TEST(Context, BuffersOfADestroyedBvhServeTheNextBuildOfTheSameSize) {
  Context context;  // its own pool, untouched by other tests
  const Mesh mesh = scenes::random_soup(3000, 7);
  cl_mem nodes = nullptr;
  std::size_t bytes = 0;
  {
    // The binary tree (test::binary()): its node buffer is the one followed.
    const Bvh first = build(context, mesh, test::binary());
    nodes = first.impl().binary()->nodes.mem();
    bytes = first.stats().bytes;
  }
  EXPECT_GT(context.impl().pool()->bytes(), 0u);
  const Bvh second = build(context, mesh, test::binary());
  EXPECT_EQ(second.impl().binary()->nodes.mem(), nodes);
  EXPECT_EQ(second.stats().bytes, bytes);  // only exact sizes are reused
  const Bvh third = build(context, scenes::random_soup(2999, 7), test::binary());
  EXPECT_NE(third.impl().binary()->nodes.mem(), nodes);
  EXPECT_LT(third.stats().bytes, bytes);
}

TEST(Context, NoPoolKeepsNoBuffersAndABvhMayOutliveItsContext) {
  ContextOptions o;
  o.buffer_pool_bytes = 0;
  auto context = std::make_unique<Context>(o);
  const Mesh mesh = scenes::random_soup(500, 3);
  { const Bvh bvh = build(*context, mesh); }
  EXPECT_EQ(context->impl().pool()->bytes(), 0u);
  Bvh survivor = build(*context, mesh);
  context.reset();  // the BVH's buffers go to a pool nobody else holds: freed with the BVH
  EXPECT_EQ(survivor.stats().triangles, 500u);
  const std::string msg = message_of([&] { trace(test::test_context(), survivor, {}); });
  EXPECT_NE(msg.find("another Context"), std::string::npos) << msg;
}

// A moved-from Context or Bvh raises Error wherever it is used (it used to dereference null);
// a moved-from Bvh still reports empty stats, and the objects they moved to work.
TEST(Context, MovedFromContextAndBvhAreClearErrors) {
  Context source;
  const Context target = std::move(source);
  const Mesh mesh = scenes::icosphere(2);
  const std::vector<Ray> rays = {
      {{0, 0, 3}, 0.0f, {0, 0, -1}, std::numeric_limits<float>::infinity()}};
  std::string msg = message_of([&] { build(source, mesh); });
  EXPECT_NE(msg.find("Context: this object was moved from"), std::string::npos) << msg;
  msg = message_of([&] { (void)source.device_name(); });
  EXPECT_NE(msg.find("moved from"), std::string::npos) << msg;
  EXPECT_FALSE(target.device_name().empty());

  Context& ctx = test::test_context();
  Bvh bvh = build(ctx, mesh);
  const Bvh moved = std::move(bvh);
  // NOLINTNEXTLINE(bugprone-use-after-move,clang-analyzer-cplusplus.Move): what is tested
  EXPECT_EQ(bvh.stats().triangles, 0u);
  for (const auto& use : std::vector<std::function<void()>>{
           [&] { trace(ctx, bvh, rays); },  // NOLINT(bugprone-use-after-move)
           [&] { occluded(ctx, bvh, rays); }, [&] { refit(ctx, bvh, mesh.vertices); }}) {
    msg = message_of(use);
    EXPECT_NE(msg.find("Bvh: this object was moved from"), std::string::npos) << msg;
  }
  EXPECT_EQ(moved.stats().triangles, mesh.triangles.size());
  EXPECT_NE(trace(ctx, moved, rays)[0].prim, kMiss);
  bvh = build(ctx, mesh);  // assigning a build makes it usable again
  EXPECT_NE(trace(ctx, bvh, rays)[0].prim, kMiss);
}

TEST(Context, EmbeddedKernelsAreOpenClC12) {
  // Every program builds with -cl-std=CL1.2 on this device (what a GPU driver would reject,
  // such as the 2.0 built-in ctz, fails here too).
  auto& ctx = test::test_context().impl();
  const std::pair<const char*, const char*> programs[] = {
      {"build/bounds.cl", "morton_bounds_partial"},
      {"build/morton.cl", "morton_codes30"},
      {"build/scan.cl", "radix_sort_scan"},
      {"build/radix_sort.cl", "radix_sort_cpu_count32"},
      {"build/gather.cl", "morton_gather_triangles"},
      {"build/apetrei.cl", "apetrei_build"},
      {"build/hlbvh_clusters.cl", "hlbvh_count_boundaries"},
      {"build/hlbvh_top.cl", "hlbvh_split"},
      {"build/hlbvh_finish.cl", "hlbvh_finish"},
      {"build/hlbvh_cluster_sah.cl", "hlbvh_cluster_sah"},
      {"build/hlbvh_layout.cl", "hlbvh_layout"},
      {"build/oibvh.cl", "oibvh_build"},
      {"build/bk_hash.cl", "traverse_bk_keys"},
      {"trace/stack.cl", "traverse_stack_closest"},
      {"trace/packet.cl", "traverse_packet_closest"},
      {"trace/stackless.cl", "traverse_bk_closest"},
      {"trace/implicit_stack.cl", "traverse_stack_implicit_closest"},
      {"trace/implicit_stackless.cl", "traverse_bk_implicit_closest"},
  };
  for (const auto& [file, kernel] : programs) {
    SCOPED_TRACE(file);
    EXPECT_NO_THROW(ctx.kernel(file, kernel));
  }
  EXPECT_NE(ctx.build_options("").find("-cl-std=CL1.2"), std::string::npos);
}

// One kernel shape per Context: the option wins, then CLBVH_KERNEL_SHAPE; it sets CLBVH_GPU in
// every kernel build and the host defaults that differ between the shapes.
TEST(Context, KernelShapeIsOneSwitch) {
  const Context& any = test::test_context();
  EXPECT_NE(any.kernel_shape(), KernelShape::Auto);
  for (const KernelShape shape : {KernelShape::Cpu, KernelShape::Gpu}) {
    ContextOptions o;
    o.device = any.device_name();
    o.kernel_shape = shape;
    Context c(o);
    const bool gpu = shape == KernelShape::Gpu;
    EXPECT_EQ(c.kernel_shape(), shape);
    EXPECT_EQ(c.kernel_shape_reason(), "ContextOptions::kernel_shape");
    EXPECT_NE(c.impl().build_options("").find(gpu ? "-DCLBVH_GPU=1" : "-DCLBVH_GPU=0"),
              std::string::npos);
    EXPECT_NE(c.describe().find(gpu ? "kernel shape:      gpu" : "kernel shape:      cpu"),
              std::string::npos)
        << c.describe();
    EXPECT_EQ(detail::resolve_traversal(c.impl(), Traversal::Auto),
              gpu ? Traversal::Stackless : Traversal::Stack);
    // Both shapes build and trace the same answers (the oracle suites check that in depth).
    const Mesh mesh = scenes::icosphere(2);
    const Bvh bvh = build(c, mesh);
    const std::vector<Ray> rays = {{{0.1f, 0.2f, 3.0f}, 0.0f, {0.0f, 0.0f, -1.0f}, 1e30f}};
    const auto hits = trace(c, bvh, rays);
    ASSERT_EQ(hits.size(), 1u);
    EXPECT_NE(hits[0].prim, kMiss);
  }
}

TEST(Context, KernelShapeFromTheEnvironment) {
  const Context& any = test::test_context();
  ContextOptions o;
  o.device = any.device_name();
  const char* was = std::getenv("CLBVH_KERNEL_SHAPE");
  const std::optional<std::string> saved = was ? std::optional<std::string>(was) : std::nullopt;
  ::setenv("CLBVH_KERNEL_SHAPE", "GPU", 1);
  EXPECT_EQ(Context(o).kernel_shape(), KernelShape::Gpu);
  EXPECT_EQ(Context(o).kernel_shape_reason(), "CLBVH_KERNEL_SHAPE");
  ::setenv("CLBVH_KERNEL_SHAPE", "cpu", 1);
  EXPECT_EQ(Context(o).kernel_shape(), KernelShape::Cpu);
  o.kernel_shape = KernelShape::Gpu;  // the option wins
  EXPECT_EQ(Context(o).kernel_shape(), KernelShape::Gpu);
  o.kernel_shape = KernelShape::Auto;
  ::setenv("CLBVH_KERNEL_SHAPE", "simd", 1);
  const std::string msg = message_of([&] { Context c(o); });
  EXPECT_NE(msg.find("CLBVH_KERNEL_SHAPE=simd is not cpu or gpu"), std::string::npos) << msg;
  if (saved) {
    ::setenv("CLBVH_KERNEL_SHAPE", saved->c_str(), 1);
  } else {
    ::unsetenv("CLBVH_KERNEL_SHAPE");
  }
}

}  // namespace
}  // namespace clbvh

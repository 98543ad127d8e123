// clbvh: bounding volume hierarchies for ray tracing, built and traversed in OpenCL kernels.
//
// The one public header. Everything a client needs is in namespace clbvh; no OpenCL type
// appears here, so the back end can change without breaking clients.
#pragma once

#include <cstddef>
#include <cstdint>
#include <glm/vec3.hpp>
#include <limits>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace clbvh {

/// What kind of failure an Error reports, for a program that acts on it rather than printing it.
enum class ErrorKind {
  InvalidArgument,  // a bad option, mesh, ray span or call: change the call
  DeviceLimit,      // valid, but beyond what this device or one of its kernels can run (a
                    // work-group size above a kernel's limit): a smaller value may work
  OutOfMemory,      // an allocation above the device's or ContextOptions::max_alloc_bytes'
                    // limit, or one the device refused: a smaller mesh or ray batch may work
  KernelBuild,      // a kernel failed to compile; the message holds the build log
  InputFile,        // a file could not be read or written, or is malformed (OBJ, tuning file)
  Device,           // no usable OpenCL device, or an OpenCL call failed otherwise
};

/// The library's only exception type. The message says what failed and where: the file and
/// line of a bad OBJ, the OpenCL call and its error name (CL_OUT_OF_RESOURCES, never -5), or the
/// kernel file and the device's build log. Beside it: the kind, and where one option or
/// allocation is at fault, its name ("BuildOptions::local_size"), the value given and the limit
/// it broke, as text (sizes in decimal; empty where they do not apply). The library never
/// calls exit or abort.
struct Error : std::runtime_error {
  explicit Error(const std::string& message, ErrorKind what = ErrorKind::InvalidArgument)
      : std::runtime_error(message), kind(what) {}
  Error(ErrorKind what, const std::string& message, std::string option_name, std::string given = {},
        std::string bound = {})
      : std::runtime_error(message),
        kind(what),
        option(std::move(option_name)),
        value(std::move(given)),
        limit(std::move(bound)) {}

  ErrorKind kind;
  std::string option;  // e.g. "BuildOptions::local_size", "TraceOptions::stack_width"
  std::string value;   // the value given, e.g. "1024", "nan"
  std::string limit;   // the limit it broke, e.g. "704" (the largest size the kernel runs)
};

/// A ray: points origin + t * dir for t in [tmin, tmax]. 32 bytes, the layout the kernels read.
/// A ray with a NaN component, a zero direction or tmin > tmax misses (it is not an error).
struct Ray {
  glm::vec3 origin;
  float tmin;
  glm::vec3 dir;  // need not be normalised; t is measured in units of |dir|
  float tmax;
};
static_assert(sizeof(Ray) == 32);

/// The closest hit of a ray. prim is the index into Mesh::triangles as the caller gave them, or
/// kMiss. u and v are the barycentric weights of the triangle's second and third vertex. A zero
/// t, u or v is always +0.
struct Hit {
  float t;
  float u;
  float v;
  std::uint32_t prim;
};
static_assert(sizeof(Hit) == 16);

/// Hit::prim of a ray that hit nothing.
inline constexpr std::uint32_t kMiss = 0xFFFFFFFFu;

/// An indexed triangle mesh. Each triangle holds three indices into vertices.
struct Mesh {
  std::vector<glm::vec3> vertices;
  std::vector<glm::uvec3> triangles;
};

/// Reads a Wavefront OBJ file. Only `v` and `f` statements count: vertices are kept as given
/// (one per `v`, in file order, no merging), polygons are triangulated as fans (v0, vk, vk+1),
/// negative (relative) indices are resolved and positive ones may refer forward. Normals,
/// texture coordinates, groups, materials (a missing mtllib is fine) and other statements are
/// ignored; `#` starts a comment; lines end in LF, CRLF or CR. Throws Error naming the file and
/// line ("scene.obj:12: malformed number '1.5x' in a vertex") for a malformed number, a NaN or
/// infinite coordinate, a vertex index that is 0 or out of range, or a face of fewer than 3
/// vertices; and naming the file and the system's reason for a file that cannot be read. Never
/// returns a partial mesh; an empty file gives an empty mesh. A gzip-compressed file (such as
/// bear_fur.obj.gz) is decompressed as it is read, whatever its name; line numbers count lines
/// of the decompressed text, and corrupt or truncated gzip data is an Error naming the file.
/// Cost: the 40 MB, 1.5-million-line bear_fur.obj takes about 1.8 s and 290 MB at the peak
/// (half of the time is our own checks).
Mesh load_obj(const std::string& path);

/// The same reader over OBJ text held in memory; `name` stands for the file in messages. Any
/// bytes are safe input: the result is a mesh that validate() accepts, or an Error.
Mesh parse_obj(std::string_view text, const std::string& name = "<memory>");

/// Checks a mesh given as arrays by the rules load_obj applies: every coordinate finite, every
/// index below the vertex count, at most 2^32 - 2 triangles. Throws Error naming the first
/// offending vertex or triangle. `what` names the mesh in the message.
void validate(const Mesh& mesh, std::string_view what = "mesh");

/// The axis-aligned box of a set of points; empty() when lower > upper on any axis.
struct Aabb {
  glm::vec3 lower{std::numeric_limits<float>::infinity()};
  glm::vec3 upper{-std::numeric_limits<float>::infinity()};
  bool empty() const { return lower.x > upper.x || lower.y > upper.y || lower.z > upper.z; }
};

/// Which builder makes the tree. Auto chooses per scene (see BuildOptions::builder). Apetrei:
/// the binary radix tree over Morton-sorted primitives, built bottom-up in one kernel
/// (Apetrei 2014). Hlbvh: Apetrei subtrees over Morton clusters, binned SAH above them
/// (Pantaleoni & Luebke 2010; Garanzha et al. 2011); a lower SAH cost for a longer build.
/// Implicit: the ostensibly-implicit tree (Chitalu, Dubach, Komura 2020, "Binary
/// Ostensibly-Implicit Trees for Fast Collision Detection"): a perfect binary tree over the
/// Morton-sorted primitives in index space, only the real nodes' boxes stored (no child
/// references; children, parent and primitive ranges follow from a node's index and n), built
/// level by level; the fastest build and the smallest tree, with a higher SAH cost (splits at
/// power-of-two positions, not at Morton boundaries). See BuildOptions::implicit_leaf_size.
enum class Builder { Auto, Apetrei, Hlbvh, Implicit };

/// Which traversal kernel answers queries. All return the same hits, bit for bit.
///  - Auto (the default): Stack on CPU devices, Stackless on others. On PoCL's CPU device Stack
///    (with its 4-wide visit, TraceOptions::stack_width) traced at 0.96-4.4x Stackless's speed
///    on the shared scenes (two runs), median 1.2-1.3 for camera rays and 3.0 for shadow rays
///    (benchmarks/README.md); on GPUs Stackless's small state is what the method was designed
///    for (not yet measured on a GPU).
///  - Stack: a private stack per ray (at least 64 entries). Each visit tests the boxes of the
///    children of the node's two children (or a child's own box where it is a leaf) at once,
///    four to a vector (stack_width 4), or the node's two children (stack_width 2). On CPU
///    devices coherent rays go in packets of 8 with one stack (TraceOptions::packets).
///  - Stackless: Binder & Keller 2016, "Efficient Stackless Hierarchy Traversal on GPUs with
///    Backtracking in Constant Time" (HPG 2016): 24 bytes of state per ray (the current node, a
///    64-bit key, a 64-bit trail and one cached hash result), backtracking through a perfect
///    hash (made by build() where Stackless is the Auto choice, else by the first Stackless
///    query: BuildOptions::stackless_hash). It was designed for GPUs; on PoCL's CPU device,
///    where Stack's stack stays in cache, it traces at 0.66-1.04x the binary Stack visit's
///    speed (median 0.85-0.89) and 0.23-1.04x the 4-wide one's (benchmarks/README.md; not yet
///    measured on a GPU). For trees deeper than 63 internal levels (Stats::depth > 63; possible
///    with 63-bit Morton codes on clustered inputs) 64-bit keys do not suffice: Stackless then runs
///    the Stack kernel for that tree, with the same results, and Stats::stackless_fallback says so.
///    The method is covered by US patent 10,706,608 (README.md); Stack avoids it.
enum class Traversal { Auto, Stack, Stackless };

/// Whether the Stack kernel traces rays in packets: PACKET (8) consecutive rays of the query
/// per work-item, one per vector lane, a node visited when any of them needs it (the same hits
/// bit for bit, see kernels/traverse_stack.cl). On PoCL's CPU device, where a work-group's
/// work-items run one after another as scalar code, the lanes do that work at once: on the
/// shared scenes camera rays traced at 1.1-3.1x the one-ray kernel's speed (1.8-2.7x at 1024 x
/// 1024), shadow rays from their hits in pixel order at 0.89-2.5x, diffuse rays of a tenth of
/// the scene at 1.15-1.29x, unbounded diffuse rays at 0.68-1.44x, and rays in random order at
/// 0.66-0.80x (benchmarks/README.md, "Ray packets").
///  - Auto (the default): packets on CPU devices when the rays are coherent in the order given:
///    in a sample of up to 256 packets at golden-ratio steps through the query, at least half
///    of those with two or more valid rays have these rays' origins in a box of diagonal at
///    most 1/16 of the tree's, and their ends (origin + unit direction x min(tmax, the tree's
///    diagonal)) in a box of at most 1/4 of it. Camera rays in row or tile order pass, as do
///    shadow rays and short diffuse rays spawned from their hits in that order; rays in random
///    order, and long diffuse rays, do not. On other devices one ray per work-item.
///  - Off: one ray per work-item (the visit of TraceOptions::stack_width).
///  - On: packets on any device.
/// Packets apply to the Stack kernel over the binary trees of Apetrei and Hlbvh; implicit trees,
/// Stackless, and the statistics variant (TraceOptions::counters) trace one ray per work-item.
enum class Packets { Auto, Off, On };

/// Which Morton code width orders the primitives. Auto picks the narrowest that keeps
/// duplicate codes rare for the scene.
enum class MortonBits { Auto, Bits30, Bits63 };

/// Options of build(). A value outside an option's range (a number cast to an enum that has
/// no such value, a threshold outside [0, 1] or NaN, ...) is an Error of kind InvalidArgument
/// whose `option` is the option ("BuildOptions::top_bins"), before any work.
struct BuildOptions {
  /// Which builder makes the tree (Stats::builder reports it). Auto takes Hlbvh when more
  /// than `duplicate_threshold` of the primitives share their 30-bit Morton code with another
  /// (detail crowded into small parts of a large box: a teapot in a stadium, furnished
  /// interiors; Auto Morton bits asks the same of `wide_codes_threshold`), else Apetrei; with
  /// morton_bits = Bits63 nothing is measured and Auto takes Apetrei. Measured (benchmarks/
  /// README.md): on the crowded scenes (sponza, sibenik, conference, a teapot in a stadium)
  /// HLBVH's SAH cost is 22-41% below Apetrei's and it traces 1.1-2.4x faster for at most
  /// 1.5x the build time, paid back within about 10^4-10^5 rays; on evenly spread scenes
  /// (bunny, sphere, random soup, the demo room) it gains 2-11% in SAH and little, noisy
  /// trace speed for 1.1-2.6x the build time, paying back after 10^4-10^5 rays at best, or
  /// never. There is no ray-count input yet: ask for Hlbvh by name where a scene of the
  /// second kind is traced with many rays per build. An empty mesh reports Apetrei. Auto
  /// takes Implicit only when told that few rays will be traced (`rays_per_build`): it
  /// builds faster (its tree stage 1.6-3.2x faster than Apetrei's) but traces at 0.3-0.6x the
  /// speed, so its build + trace time is the lowest only below 1.5k-19k rays per build on the
  /// shared scenes and the demo room (0.05-0.25 rays per triangle; benchmarks/README.md).
  Builder builder = Builder::Auto;
  /// Morton code width. Auto takes 30 bits unless more than `wide_codes_threshold` of the
  /// primitives share their 30-bit code with another, then 63 bits: the 63-bit order follows
  /// from the 30-bit one by sorting each run of equal 30-bit codes (the same order as a sort
  /// of the 63-bit codes; a run longer than 4096 primitives sorts them all again). The code
  /// and sort stages then take 0.5-0.6x the time of a second full pass (sponza, sibenik,
  /// bear_fur).
  MortonBits morton_bits = MortonBits::Auto;
  /// Fraction of duplicate 30-bit codes above which Auto takes HLBVH (see `builder`).
  double duplicate_threshold = 0.01;
  /// Fraction of duplicate 30-bit codes above which Auto Morton bits takes 63 bits, in [0, 1].
  /// Measured (benchmarks/README.md, "Morton code width"): 63-bit codes left the SAH cost and
  /// the node visits per camera ray of Apetrei and HLBVH trees unchanged (to 0.01% and 2
  /// decimals) on sponza (9% duplicates), sibenik (9%), conference (85%) and a teapot in a
  /// room at 54%, and cut the visits by 15-17% at 97% and 36-50% at 99.7-99.9% (the teapot in
  /// ever larger rooms), while the 63-bit pass costs about 1.1 ms of sponza's 10-12 ms
  /// Apetrei build.
  double wide_codes_threshold = 0.9;
  /// How many rays the caller means to trace with the tree before building it again (0:
  /// unknown). Builder::Auto takes Implicit when 0 < rays_per_build <= triangles / 8: the
  /// break-even ray counts measured against the best other builder lie at 0.05-0.25 rays per
  /// triangle, and within a factor of 2 of it either choice costs at most about 1.2x the
  /// other's build + trace time. Other builders ignore it.
  std::uint64_t rays_per_build = 0;
  /// SAH subtree collapse: subtrees of at most this many primitives become one leaf where
  /// that lowers the SAH cost (cT = cI = 1). 1 keeps one primitive per leaf.
  unsigned max_leaf_size = 4;
  /// Implicit: primitives per leaf, 0 (auto) or a power of two up to 64 (Error otherwise). The
  /// leaves hold consecutive runs of that many sorted primitives (the last one fewer). 0 builds
  /// the tree with leaf size 1 and keeps the leaf size among 1, 2, 4, 8, 16 with the lowest
  /// SAH cost (cT = cI = 1, as Stats::sah_cost; the five costs come from that one build, and
  /// a larger leaf size's tree is a prefix of its memory), costing the build of leaf size 1.
  /// Stats::implicit_leaf_size reports the size used. max_leaf_size does not apply.
  unsigned implicit_leaf_size = 0;
  /// Implicit: store each box in 6 bytes instead of 24, its coordinates in 8 bits on an exact
  /// power-of-two grid over an ancestor 1 to 4 levels up (kernels/types.h), rounded outward, so
  /// no ray misses what it hits with exact boxes (the same hits, bit for bit). The tree then
  /// takes 53 bytes per triangle at leaf size 1 instead of 88 (Apetrei: 112), its SAH cost
  /// (Stats::sah_cost, of the stored boxes; the leaf size is still chosen on the exact ones)
  /// grows by 1-2%, but decoding costs time: about half the trace speed of exact boxes, and a
  /// second pass that makes the tree stage about 2.2x as long (2^20 triangles). Off by
  /// default for that reason; take it where memory is short. Stats::implicit_quantized says
  /// whether it happened: a scene wider than about 3.39e38 on some axis keeps exact boxes.
  /// Figures: benchmarks/README.md.
  bool implicit_quantize = false;
  /// Work-group size of the build kernels (Morton codes, Apetrei, the HLBVH cluster and
  /// top-level kernels, the implicit tree); 0 picks the device default, lowered to what each
  /// kernel runs. The radix sort has its own tuned shape. An explicit size above
  /// CL_DEVICE_MAX_WORK_GROUP_SIZE, or above what one of the kernels runs (its
  /// CL_KERNEL_WORK_GROUP_SIZE; on PoCL's CPU device also the worker thread's stack over the
  /// kernel's private bytes per work-item, which holds only a few hundred of Implicit's
  /// oibvh_build, whose work-items keep arrays of 64 boxes), is an Error of kind DeviceLimit
  /// naming this option, the kernel and the limit, raised before that kernel runs. Lowered
  /// instead, and reported in Stats::local_size_lowered: the Apetrei kernel (at most 256 on
  /// devices other than GPUs, where each work-item keeps a private stack of 8 KB), the HLBVH
  /// top-level kernels and the Stackless hash kernels.
  std::size_t local_size = 0;
  /// Hlbvh: the clusters are the runs of Morton-sorted primitives whose codes share their top
  /// `cluster_bits` bits, i.e. the occupied cells of a grid of 2^cluster_bits cells over the
  /// centroid box (15: 32 x 32 x 32), the same cells for 30- and 63-bit codes. Each cluster's
  /// subtree is the Apetrei (radix) tree over its primitives; the levels above the clusters are
  /// built by binned SAH. More bits mean more clusters: more SAH levels (a lower SAH cost) and
  /// a longer top-level build, about 0.5-1 us per cluster on 2 PoCL cores. 0 gives one
  /// cluster, i.e. exactly the Apetrei tree; values above the code width act as the code
  /// width (clusters are runs of equal codes). Default 15, by measurement on the shared scenes
  /// (benchmarks/README.md): 15 keeps the build within 1.0-1.4x of Apetrei's; 18 lowers the
  /// SAH cost by another 3-8% for 1.1-1.5x the build time of 15.
  unsigned cluster_bits = 15;
  /// Hlbvh with cluster_sah: where the scene has fewer than one cluster per 8 primitives at
  /// cluster_bits bits, the build takes the fewest more bits, up to this many (and the code
  /// width), that give at least that many (or the most bits where none does); one more kernel
  /// and host read find the counts of every prefix length at once. Stats::cluster_bits reports
  /// the bits used. At most cluster_bits: exactly cluster_bits. Measured (benchmarks/README.md):
  /// cluster_sah's subtrees get cheaper as the clusters shrink while only its top levels grow,
  /// so more bits cost it little and gain SAH where the default grid is coarse for the scene
  /// (bear_fur's 924k triangles in 18,019 clusters at 15 bits: SAH 130.8, at 21 bits 113.0 for
  /// a build about as fast). Plain HLBVH keeps cluster_bits (more bits cost it 2-3x the build).
  unsigned cluster_bits_max = 21;
  /// Hlbvh: bins per axis of each top-level SAH split, 2..32 (Error otherwise). A node over m
  /// clusters uses min(top_bins, m) (more bins than clusters cost time and gain nothing
  /// measurable).
  unsigned top_bins = 32;
  /// Hlbvh: a quality pass in place of the Apetrei subtrees. The top tree over the clusters
  /// is built first; the clusters are laid out in its order, so that every top-level node
  /// covers a contiguous range of primitives; then the maximal top-level subtrees of at most
  /// 32 primitives (and each larger cluster) are rebuilt from their primitives, one
  /// work-item each, in private memory: a full SAH sweep over the three sorted orders (ranges
  /// of at most max_leaf_size primitives stay one leaf where their best split with leaf
  /// children is no cheaper), then the optimal SAH collapse of max_leaf_size. Below 32
  /// primitives the tree is thus no longer bound to the Morton grid, and leaves may merge
  /// primitives of several clusters. Clusters above 64 primitives are cut into runs of equal
  /// size of at most 64 Morton-ordered primitives first, which the top tree splits by their
  /// boxes (Stats::cluster_count counts the runs). The Morton codes only make the clusters and
  /// those runs, so Auto Morton bits keep 30 bits even where the codes crowd (Stats::morton_bits).
  /// Measured on the shared scenes (benchmarks/README.md; with cluster_bits_max's growth of
  /// the grid): SAH cost 0.98-1.09x that of Embree's binned-SAH (MEDIUM) build in the same
  /// convention on the seven larger shared scenes (cluster bits 15-21; 0.96x on the Cornell
  /// box), 7-23% below the default HLBVH's, fewer node visits per primary ray; the rebuild
  /// costs about 4 times the CPU time of the Apetrei kernel it replaces (the whole build
  /// 0.67-0.80x Embree MEDIUM's time on bunny, sponza and sibenik, 0.56-0.74x on the scenes of
  /// 250k triangles and more, 1.3-1.45x on the 6k-triangle teapot and 12x on the 36-triangle
  /// Cornell box, where fixed costs dominate, 2026-12-24; 1.8x plain HLBVH's on a
  /// 2^20-triangle soup), and
  /// where primitives coincide the 30-bit codes it keeps cost quality (3000 coincident
  /// triangles: SAH 369 against 275 with plain HLBVH's 63-bit codes, `clbvh bench
  /// --stability`), so it is off by default (benchmarks/README.md). With one cluster (cluster_bits
  /// 0, fewer than two primitives, or one cluster of at most 64 primitives) the tree is
  /// Apetrei's either way. refit() keeps either topology
  /// (Stats::top_depth then counts the top levels above the rebuilt subtrees).
  bool cluster_sah = false;
  /// When the perfect hash of Traversal::Stackless is made (Stats::hash_ms). false: by build()
  /// only where Traversal::Auto means Stackless (non-CPU devices), elsewhere by the first
  /// Stackless query on the tree, which then pays hash_ms once (about 10-25% of an Apetrei
  /// build) and updates hash_ms, hash_bytes, bytes and stackless_fallback; a CPU caller who
  /// traces with Auto or Stack never pays it. true: by build() on every device (in build_ms).
  /// Implicit trees need no hash.
  bool stackless_hash = false;
};

/// Per-ray traversal work, from the statistics variant of the traversal kernels.
struct TraversalCounters {
  std::uint32_t node_visits;     // internal nodes fetched
  std::uint32_t triangle_tests;  // ray/triangle tests
};

/// Options of trace() and occluded(), checked as BuildOptions are (before any work, also for
/// an empty query).
struct TraceOptions {
  /// The traversal kernel (see Traversal): Auto by default, Stack on CPU devices and
  /// Stackless on others. Stackless runs the Stack kernel on a tree where
  /// Bvh::Stats::stackless_fallback is set.
  Traversal traversal = Traversal::Auto;
  /// The visit of the Stack kernel over the binary trees of Apetrei and Hlbvh: 4 tests the
  /// up to four grandchildren of a node in one vector step and keeps a stack of (child,
  /// entry distance) pairs, 12 bytes per entry, so that a pop beyond the closest hit is
  /// dropped unread; 2 tests the two children, 4 bytes per entry. 0 (the default) takes 4 on
  /// CPU devices, where on PoCL it traced shadow rays at 2.2-3.5x the speed of 2 and camera
  /// and diffuse rays at 0.75-1.28x, median 1.06-1.08 (benchmarks/README.md), and 2 on others (not
  /// measured on a GPU). Other values are an Error. Implicit trees have one visit, and
  /// Stackless ignores it.
  unsigned stack_width = 0;
  /// Ray packets of the Stack kernel (see Packets): Auto by default.
  Packets packets = Packets::Auto;
  /// Work-group size of the traversal kernel; 0 picks the device default. A size above what
  /// the kernel runs (as for BuildOptions::local_size) is an Error of kind DeviceLimit naming
  /// this option and the limit; nothing is launched.
  std::size_t local_size = 0;
  /// When not null, the statistics variant of the kernel runs (a separate build of the
  /// kernel; the default variant has no counting code at all) and fills one entry per ray.
  std::vector<TraversalCounters>* counters = nullptr;
};

/// What kind of device a Context runs on.
enum class DeviceType { Cpu, Gpu, Other };

/// Which of the two forms of the kernels and their launch defaults a Context uses. Cpu: few
/// work-items, each looping over a long contiguous run (suits PoCL, which runs a work-group's
/// items one after another on one thread). Gpu: one work-item per element in full groups, short
/// loops. Both are correct on every device; they differ in speed. Auto: Gpu on GPUs and
/// accelerators, and on CPU devices that cut long loops short (Mesa's llvmpipe, see
/// ContextOptions::kernel_shape); Cpu on other CPU devices.
enum class KernelShape { Auto, Cpu, Gpu };

/// How a Context chooses its device. Leave everything empty for the default.
struct ContextOptions {
  /// Device selector: "gpu", "cpu", or a substring of the device name (case-insensitive).
  /// Empty means the CLBVH_DEVICE environment variable, and if that is unset too: the first
  /// GPU of any platform, else the first CPU device (PoCL).
  std::string device;
  /// Extra OpenCL C build options appended to every kernel build (e.g. "-DCLBVH_STATS=1").
  /// Part of the program cache key. A build they break is an Error of kind KernelBuild naming
  /// this option; a last word -I or -D without its argument is refused by the constructor
  /// (PoCL crashes on it).
  std::string build_options;
  /// Refuse device allocations above this many bytes, in addition to the device's own
  /// CL_DEVICE_MAX_MEM_ALLOC_SIZE. 0 means the device limit only. Lets tests simulate a device
  /// with little memory.
  std::size_t max_alloc_bytes = 0;
  /// Device memory of destroyed Bvh objects that the Context keeps to reuse for the next
  /// allocation of exactly the same size (rebuilding a mesh, a frame of an animation): fresh
  /// memory costs page faults on first use (about 0.3 s per 100 MB on CPU devices), reused
  /// memory does not. The oldest buffers beyond this many bytes are freed; 0 keeps none.
  std::size_t buffer_pool_bytes = std::size_t{512} << 20;
  /// The per-device file of tuned work-group sizes that `clbvh tune` writes. Empty means
  /// $CLBVH_TUNING_FILE if set, else $XDG_CACHE_HOME/clbvh/<device>.tune, else
  /// ~/.cache/clbvh/<device>.tune. A missing file means the built-in defaults; a malformed
  /// one, or one tuned for another device, throws Error naming the file and line (format:
  /// host/tuning.hpp). Explicit sizes (BuildOptions::local_size, TraceOptions::local_size)
  /// still win over the file.
  std::string tuning_file;
  /// false: ignore any tuning file and use the built-in defaults.
  bool use_tuning = true;
  /// The kernel shape, resolved once when the Context is made: it sets CLBVH_GPU in every
  /// kernel build and every host default that depends on it (the sort variant, Auto's
  /// traversal, packets and stack width, work-group sizes). Auto reads CLBVH_KERNEL_SHAPE
  /// (cpu or gpu; any other value throws Error), else chooses by device as KernelShape says.
  KernelShape kernel_shape = KernelShape::Auto;
};

namespace detail {
class ContextImpl;
}

/// An OpenCL device with its queue, compiled kernels and reusable buffers. Creating one costs
/// about 0.1 s plus one kernel build per program (about 1 s cold on PoCL, 50 ms from PoCL's
/// cache). Not thread-safe: use one Context per thread. Throws Error when no OpenCL platform
/// exists (with a hint to install PoCL) or when the selector matches no device.
class Context {
 public:
  Context();
  explicit Context(const ContextOptions& options);
  ~Context();
  Context(Context&&) noexcept;
  Context& operator=(Context&&) noexcept;
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  /// CL_DEVICE_NAME of the chosen device, e.g. "pthread-haswell-AMD EPYC".
  std::string device_name() const;
  /// CL_PLATFORM_NAME of the chosen device's platform.
  std::string platform_name() const;
  DeviceType device_type() const;
  /// The kernel shape in use (never Auto) and why it was chosen.
  KernelShape kernel_shape() const;
  std::string kernel_shape_reason() const;
  /// Why this device was chosen ("CLBVH_DEVICE=cpu", "first GPU", ...).
  std::string selection_reason() const;
  /// A multi-line report of the device: name, platform, driver, limits.
  std::string describe() const;

  /// The implementation, for the library's own algorithms and tests. Every use of a
  /// moved-from Context (this and every call above, build(), trace(), ...) throws Error.
  detail::ContextImpl& impl();
  const detail::ContextImpl& impl() const;

 private:
  std::unique_ptr<detail::ContextImpl> impl_;
};

namespace detail {
class BvhImpl;
}

/// A BVH on the device of the Context that built it, with the triangles in its own order.
/// Movable, not copyable; usable only with that Context (others raise Error). A moved-from
/// Bvh reports empty stats() and raises Error everywhere else.
class Bvh {
 public:
  /// Figures of a build; every field is measured, none estimated.
  struct Stats {
    std::size_t triangles = 0;  // primitives given
    std::size_t nodes = 0;      // reachable internal nodes
    std::size_t leaves = 0;     // reachable leaves
    std::size_t depth = 0;      // internal nodes on the longest root-to-leaf path
    std::size_t bytes = 0;      // everything the BVH holds on the device
    /// Implicit: primitives per leaf of the tree built (BuildOptions::implicit_leaf_size, or
    /// the size auto chose); 0 for the other builders and for an empty mesh.
    unsigned implicit_leaf_size = 0;
    /// Implicit: whether the boxes are stored quantised (BuildOptions::implicit_quantize).
    bool implicit_quantized = false;
    double sah_cost = 0.0;               // (sum inner areas + sum leaf area * prims) / root area
    double build_ms = 0.0;               // wall time of build(): mesh in, finished tree out
    Builder builder = Builder::Apetrei;  // the builder that ran (Auto resolved)
    unsigned morton_bits = 0;            // 30 or 63
    std::size_t duplicate_codes = 0;     // primitives whose 30-bit code repeats an earlier one
    /// Device time per stage, from OpenCL profiling events (ms); on a device whose profiling
    /// timestamps are unusable (Mesa 22.3's Rusticl) wall time instead, the queue finished at
    /// each stage boundary (`clbvh info`: "stage times"). collapse_ms is 0 for
    /// Apetrei, whose SAH collapse runs inside the build kernel (its time is in build_ms).
    /// For Hlbvh, build_ms is the Apetrei kernel over the clusters and top_ms the rest.
    struct Stages {
      double upload_ms = 0, bounds_ms = 0, codes_ms = 0, sort_ms = 0, build_ms = 0, collapse_ms = 0;
      /// Hlbvh: finding the clusters, the binned-SAH top levels and their bottom-up boxes and
      /// figures (ms, device time); 0 for the other builders.
      double top_ms = 0;
    } stages;
    /// Hlbvh: clusters the primitives fell into (1 for the other builders, 0 for an empty mesh).
    std::size_t cluster_count = 0;
    /// Hlbvh: the prefix bits of the clusters (BuildOptions::cluster_bits, or more with
    /// cluster_sah and cluster_bits_max; at most the Morton width); 0 for the other builders.
    unsigned cluster_bits = 0;
    /// Hlbvh: internal levels of the top tree over the clusters (0 with one cluster and for
    /// the other builders); `depth` counts them too.
    std::size_t top_depth = 0;
    /// Traversal::Stackless: device time (ms) of building the key -> node perfect hash, at the
    /// end of build() (included in build_ms) or at the first Stackless query (see
    /// BuildOptions::stackless_hash; 0 until then): the keys of the internal nodes with two
    /// internal children (the only ones backtracking looks up) by a parallel top-down walk, then a
    /// two-level FKS hash (Fredman, Komlos, Szemeredi 1984): one bucket per two internal
    /// nodes, s^2 slots for a bucket of s >= 2 keys, the key of a one-key bucket in its head.
    /// About 1.2-2 ms for 70k triangles on PoCL's 2-core CPU device, 10-23% of build_ms. 0 when
    /// no hash is built (a leaf root, an empty mesh, the fallback). refit() keeps the hash:
    /// the topology does not change.
    double hash_ms = 0.0;
    /// Device bytes of that hash, also counted in `bytes`: 8 per bucket and 4 per slot, about
    /// 6 per reachable internal node (5% of the BVH).
    std::size_t hash_bytes = 0;
    /// True when Traversal::Stackless runs the Stack kernel for this tree: depth > 63 (64-bit
    /// keys hold 63 levels), or, never expected, no perfect hash was found. The answers are
    /// the same either way; only the traversal state per ray differs.
    bool stackless_fallback = false;
    /// The smallest size an explicit BuildOptions::local_size was lowered to where a kernel's
    /// contract lowers it (see BuildOptions::local_size); 0 when none was lowered.
    std::size_t local_size_lowered = 0;
  };

  Bvh();
  ~Bvh();
  Bvh(Bvh&&) noexcept;
  Bvh& operator=(Bvh&&) noexcept;
  Bvh(const Bvh&) = delete;
  Bvh& operator=(const Bvh&) = delete;

  /// The figures of the build (all zero for a default-constructed or moved-from Bvh).
  const Stats& stats() const;

  /// The implementation, for the library's own algorithms and tests. Every use of a
  /// moved-from Bvh other than stats(), assignment and destruction (refit(), trace(), ...)
  /// throws Error.
  detail::BvhImpl& impl();
  const detail::BvhImpl& impl() const;

 private:
  std::unique_ptr<detail::BvhImpl> impl_;
};

/// Builds a BVH over `mesh` on the context's device. Validates the mesh first (as validate()
/// does). An empty mesh gives an empty BVH that every ray misses.
Bvh build(Context& context, const Mesh& mesh, const BuildOptions& options = {});

/// Recomputes the boxes of `bvh` on the device for moved vertices of the same triangles, keeping
/// its topology. Throws Error when the vertex count differs or a vertex is not finite.
void refit(Context& context, Bvh& bvh, std::span<const glm::vec3> vertices);

/// The closest hit of every ray (prim == kMiss where nothing is hit). On a device without
/// single-precision denormals (CL_FP_DENORM) ray components below 2^-126 count as zeros.
std::vector<Hit> trace(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                       const TraceOptions& options = {});

/// 1 for every ray that hits anything in [tmin, tmax], else 0 (any-hit, early exit).
std::vector<std::uint8_t> occluded(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                                   const TraceOptions& options = {});

/// trace() and occluded() into the caller's memory (`out` holds one entry per ray, else
/// Error), for callers that trace every frame and keep their result buffers.
void trace_into(Context& context, const Bvh& bvh, std::span<const Ray> rays, std::span<Hit> out,
                const TraceOptions& options = {});
void occluded_into(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                   std::span<std::uint8_t> out, const TraceOptions& options = {});

/// A multi-line report of every OpenCL platform and device on this machine, which one a
/// default Context would choose and why. Used by `clbvh info`.
std::string describe_platforms();

/// The library version, "major.minor.patch".
std::string_view version();

/// Deterministic procedural scenes for tests, demos and benchmarks (same seed, same mesh).
namespace scenes {
/// A closed icosphere of the given centre and radius, triangles facing outward: 20 *
/// 4^subdivisions triangles and 10 * 4^subdivisions + 2 shared vertices. Throws Error unless
/// 0 <= subdivisions <= 10 and the radius is positive and finite.
Mesh icosphere(int subdivisions, glm::vec3 center = glm::vec3(0.0f), float radius = 1.0f);
/// n random triangles in the unit cube, edges up to `max_edge` long (each triangle's corners
/// lie in a cube of side max_edge / sqrt(3)), 3n unshared vertices. Throws Error unless
/// max_edge is positive and finite.
Mesh random_soup(std::size_t n, std::uint32_t seed, float max_edge = 0.1f);
/// A closed box room [-1,1]^3 whose six walls are each split into `cells` x `cells` quads of
/// two triangles, facing inward: 12 cells^2 triangles, 6 cells^2 + 2 vertices shared along the
/// seams, so the room is watertight. Throws Error unless 1 <= cells <= 18918.
Mesh closed_room(int cells);
/// A teapot in a stadium: an icosphere of radius 0.01 at the origin with
/// `object_subdivisions`, then a closed room of 12 triangles facing inward with walls at
/// +-`room_half_size`. Throws Error unless room_half_size is finite and above 0.01.
Mesh dense_object_in_room(int object_subdivisions, float room_half_size = 1000.0f);
/// The demo scene of `./run.sh`: the closed room [-1,1]^3 (floor at y = -1, 8 x 8 cells per
/// wall) holding spheres of radius 0.4, 0.25, 0.06 (ten) and 0.02, a pillar and a low box;
/// 31,088 triangles, every object closed. Made for a camera inside the room.
Mesh demo();
}  // namespace scenes

}  // namespace clbvh

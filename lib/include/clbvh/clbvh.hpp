// clbvh: bounding volume hierarchies for ray tracing, built and traversed in OpenCL kernels.
//
// The one public header. Everything a client needs is in namespace clbvh; no OpenCL type
// appears here, so the back end can change without breaking clients. Each item below states
// its contract, its cost and the Error it raises; measured figures are in docs/RESULTS.md and
// the reasons for the defaults in docs/DECISIONS.md.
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

// The deprecated fields of BuildOptions and Bvh::Stats (CHANGELOG.md) warn where a program names
// them, not in the special members that copy them.
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
#endif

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

/// Reads a Wavefront OBJ file, gzip-compressed or not (whatever its name). Only `v` and `f`
/// count: vertices as given (no merging), polygons as fans (v0, vk, vk+1), negative indices
/// resolved; normals, texture coordinates, groups, materials and other statements are ignored;
/// `#` starts a comment; lines end in LF, CRLF or CR. An empty file gives an empty mesh; never a
/// partial one. Cost: one pass over the text, holding the text and the mesh in memory.
/// Throws Error (InputFile) naming the file and line of the decompressed text ("scene.obj:12:
/// malformed number '1.5x' in a vertex") for a malformed number, a NaN or infinite coordinate,
/// a vertex index that is 0 or out of range, a face of fewer than 3 vertices, or corrupt gzip
/// data; and naming the file and the system's reason where it cannot be read.
Mesh load_obj(const std::string& path);

/// The same reader over OBJ text held in memory; `name` stands for the file in messages. Any
/// bytes are safe input: the result is a mesh that validate() accepts, or an Error.
Mesh parse_obj(std::string_view text, const std::string& name = "<memory>");

/// Checks a mesh given as arrays by the rules load_obj applies: every coordinate finite, every
/// index below the vertex count, at most 2^32 - 2 triangles. One pass, no allocation. Throws
/// Error (InvalidArgument) naming the first offending vertex or triangle; `what` names the mesh
/// in the message.
void validate(const Mesh& mesh, std::string_view what = "mesh");

/// The axis-aligned box of a set of points; empty() when lower > upper on any axis.
struct Aabb {
  glm::vec3 lower{std::numeric_limits<float>::infinity()};
  glm::vec3 upper{-std::numeric_limits<float>::infinity()};
  bool empty() const { return lower.x > upper.x || lower.y > upper.y || lower.z > upper.z; }
};

/// Which builder makes the tree; Stats::builder reports the one that ran. Every builder first
/// computes the scene box, Morton codes and a radix sort of them (O(n) work each).
///  - Auto: chosen per scene by the rules of BuildOptions::builder.
///  - Apetrei: the binary radix tree over the Morton-sorted primitives, built bottom-up in one
///    kernel with the SAH collapse of BuildOptions::max_leaf_size (Apetrei 2014, "Fast and
///    Simple Agglomerative LBVH Construction"). O(n); about 112 bytes per triangle.
///  - Hlbvh: Apetrei subtrees over Morton clusters, binned SAH above them (Pantaleoni & Luebke
///    2010; the work queues of Garanzha, Pantaleoni & McAllister 2011): a lower SAH cost for a
///    longer build; the knobs are BuildOptions::hlbvh.
///  - Implicit: the ostensibly-implicit tree (Chitalu, Dubach & Komura 2020, "Binary
///    Ostensibly-Implicit Trees for Fast Collision Detection"): a perfect binary tree over the
///    sorted primitives in index space, only the real nodes' boxes stored (children, parent and
///    ranges follow from a node's index and n), built level by level. The cheapest build and
///    the smallest tree, with a higher SAH cost (splits at power-of-two positions).
enum class Builder { Auto, Apetrei, Hlbvh, Implicit };

/// Which traversal kernel answers queries. All return the same hits, bit for bit.
///  - Auto (the default): Stack on devices with the cpu kernel shape, Stackless on others.
///  - Stack: a private stack per ray, sized from the tree's depth (at least 64 entries). Each
///    visit tests the boxes of the node's up to four grandchildren in one vector step
///    (TraceOptions::stack_width 4) or its two children (2). On CPU devices coherent rays go in
///    packets of 8 with one stack (TraceOptions::packets).
///  - Stackless: Binder & Keller 2016, "Efficient Stackless Hierarchy Traversal on GPUs with
///    Backtracking in Constant Time" (HPG 2016): a constant state per ray (node, 64-bit key,
///    64-bit trail, a cache of postponed nodes), backtracking through a perfect hash of the
///    internal nodes where the cache holds no answer. Its visit follows
///    TraceOptions::stack_width as Stack's does: 4 tests the up to four grandchildren in one
///    vector step and descends two levels at a time, with the 4 nodes postponed last cached
///    (84 bytes of state); 2 tests the two children, with the one postponed last cached (24
///    bytes). The hash (Stats::stackless.hash_ms) is made as
///    BuildOptions::stackless.hash_at_build says. A tree deeper than 63 internal levels
///    (Stats::depth > 63) does not fit 64-bit keys: Stackless then runs the Stack kernel for
///    it, with the same results, and Stats::stackless.fallback says so.
///    The method is covered by US patent 10,706,608 (README.md); Stack avoids it.
/// On a wide tree (BuildOptions::width 4 or 8) every value runs the wide stack kernel: one ray
/// per work-item, the node's children's boxes and the leaf's triangles tested lane by lane, the
/// hit children pushed nearest first (none pushed when one is hit), or ray packets where
/// TraceOptions::packets says so; a wide tree has no Binder-Keller hash, and
/// Stats::stackless.fallback says so.
enum class Traversal { Auto, Stack, Stackless };

/// Whether the Stack kernel traces rays in packets: PACKET (8) consecutive rays of the query
/// per work-item, one per vector lane, a node visited when any of them needs it, each test done
/// lane by lane with the one-ray operations (the same hits, bit for bit). Packets pay where
/// neighbouring rays stay close together and lose where they do not. They apply to the Stack
/// kernel over Apetrei and Hlbvh trees, binary and wide (kernels/trace/packet.cl and
/// wide_packet.cl: each wide node fetch serves the packet's rays, its children's boxes tested
/// one after another on all lanes); implicit trees, Stackless over a binary tree and the
/// statistics variant (TraceOptions::counters) trace one ray per work-item.
///  - Auto (the default): on CPU devices, packets when the rays are coherent in the order
///    given: of up to 256 packets sampled at golden-ratio steps through the query, at least half
///    of those with two or more valid rays have their origins in a box of diagonal at most 1/16
///    of the tree's and their ends (origin + unit direction x min(tmax, the tree's diagonal))
///    in a box of at most 1/4 (camera rays in row or tile order and the shadow and short diffuse
///    rays spawned from them pass; random order and long diffuse rays do not). On other
///    devices one ray per work-item.
///  - Off: one ray per work-item (the visit of TraceOptions::stack_width).
///  - On: packets on any device.
enum class Packets { Auto, Off, On };

/// Which Morton code width orders the primitives. Auto picks the narrowest that keeps
/// duplicate codes rare for the scene (BuildOptions::wide_codes_threshold).
enum class MortonBits { Auto, Bits30, Bits63 };

/// Options of build(). The fields every builder reads are flat; the knobs of one builder or one
/// traversal are in their own group (hlbvh, implicit, stackless), which the others ignore. A
/// value outside an option's range (a number cast to an enum that has no such value, a
/// threshold outside [0, 1] or NaN, ...) is an Error of kind InvalidArgument whose `option` is
/// the option ("BuildOptions::hlbvh.top_bins"), before any work.
///
/// The fields that moved into the groups keep their old names for one release, [[deprecated]]
/// (CHANGELOG.md): each is a plain member with the old default, so old code that assigns,
/// reads, copies or designates it compiles as before. build() takes an old field that differs
/// from its default in place of the new one; an old field left at its default leaves the new
/// one in force. Reading an old field gives what was written to it, not the group's value.
struct BuildOptions {
  /// Which builder makes the tree (Stats::builder reports it). Auto counts the primitives whose
  /// 30-bit Morton code repeats (one kernel and one read) and takes Hlbvh above
  /// `duplicate_threshold` of them (detail crowded into small parts of a large box: a teapot in
  /// a stadium, furnished interiors), else Apetrei; with morton_bits = Bits63 it counts nothing
  /// and takes Apetrei. It takes Implicit only when 0 < rays_per_build <= triangles / 8, where
  /// the cheaper build outweighs the slower trace. An empty mesh reports Apetrei.
  Builder builder = Builder::Auto;
  /// Morton code width. Auto takes 30 bits unless more than `wide_codes_threshold` of the
  /// primitives share their 30-bit code with another, then 63 bits: the 63-bit order follows
  /// from the 30-bit one by sorting each run of equal 30-bit codes (the order a full sort of
  /// the 63-bit codes gives; a run longer than 4096 primitives sorts them all again), which
  /// costs less than a second full code and sort pass.
  MortonBits morton_bits = MortonBits::Auto;
  /// Fraction of duplicate 30-bit codes above which Auto takes HLBVH (see `builder`), in [0, 1].
  double duplicate_threshold = 0.01;
  /// Fraction of duplicate 30-bit codes above which Auto Morton bits takes 63 bits, in [0, 1].
  /// Below it the wider codes do not change the tree a ray walks enough to pay for their pass.
  double wide_codes_threshold = 0.9;
  /// How many rays the caller means to trace with the tree before building it again (0:
  /// unknown). Builder::Auto takes Implicit when 0 < rays_per_build <= triangles / 8. Other
  /// builders ignore it.
  std::uint64_t rays_per_build = 0;
  /// SAH subtree collapse: subtrees of at most this many primitives become one leaf where
  /// that lowers the SAH cost (cT = cI = 1). 1 keeps one primitive per leaf. Apetrei and
  /// Hlbvh; Implicit uses implicit.leaf_size.
  unsigned max_leaf_size = 4;
  /// Children per node of the finished tree: 2 (the binary tree the builder makes), 4 or 8
  /// (that tree collapsed on the device into a wide BVH: each node a binary node with its
  /// largest-area descendants opened until it holds `width` children, the greedy collapse of
  /// Wald, Benthin & Boulos 2008; leaves of at most min(max_leaf_size, width) primitives by
  /// the builder's SAH collapse). A wide node keeps its children's boxes lane by lane, so a ray
  /// tests all of them in one vector step, and its leaves keep their triangles lane by lane, so
  /// a ray tests a whole leaf in one vector step (the same hits, bit for bit). 0 (the default,
  /// Auto): the width the tuning file names for the device (`clbvh tune`), else 4 with the cpu
  /// kernel shape and 2 with the gpu one (and on Mesa's llvmpipe, where the wide kernels run
  /// slowly, and where stackless.hash_at_build asks for Stackless's binary tree; 8 where
  /// wide.compress asks for it). Implicit trees are binary (0 or 2, else Error). Any
  /// other value is an Error (InvalidArgument). Cost: one kernel pair per level of the wide
  /// tree after the binary build (Stats::stages.collapse_ms); a wide tree holds neither the
  /// binary nodes nor the Morton codes (it refits level by level) and no Stackless hash (see
  /// Traversal::Stackless). Stats::width reports the width built. At most 268435455 triangles.
  unsigned width = 0;
  /// Deprecated: implicit.leaf_size.
  [[deprecated("use BuildOptions::implicit.leaf_size")]] unsigned implicit_leaf_size = 0;
  /// Deprecated: implicit.quantize.
  [[deprecated("use BuildOptions::implicit.quantize")]] bool implicit_quantize = false;
  /// Work-group size of the build kernels (Morton codes, Apetrei, the HLBVH cluster and
  /// top-level kernels, the implicit tree); 0 picks the device default (or the tuning file's),
  /// lowered to what each kernel runs. The radix sort has its own tuned shape. An explicit
  /// size above CL_DEVICE_MAX_WORK_GROUP_SIZE, or above what one of the kernels runs (its
  /// CL_KERNEL_WORK_GROUP_SIZE; on PoCL's CPU device also the worker thread's stack over the
  /// kernel's private bytes per work-item, which limits Implicit's oibvh_build to a few
  /// hundred), is an Error of kind DeviceLimit naming this option, the kernel and the limit,
  /// raised before that kernel runs. Lowered instead, and reported in Stats::local_size_lowered:
  /// the Apetrei kernel (at most 256 on devices other than GPUs, where each work-item keeps a
  /// private stack of 8 KB), the HLBVH top-level kernels and the Stackless hash kernels.
  std::size_t local_size = 0;
  /// Deprecated: hlbvh.cluster_bits.
  [[deprecated("use BuildOptions::hlbvh.cluster_bits")]] unsigned cluster_bits = 15;
  /// Deprecated: hlbvh.cluster_bits_max.
  [[deprecated("use BuildOptions::hlbvh.cluster_bits_max")]] unsigned cluster_bits_max = 21;
  /// Deprecated: hlbvh.top_bins.
  [[deprecated("use BuildOptions::hlbvh.top_bins")]] unsigned top_bins = 32;
  /// Deprecated: hlbvh.cluster_sah.
  [[deprecated("use BuildOptions::hlbvh.cluster_sah")]] bool cluster_sah = false;
  /// Deprecated: stackless.hash_at_build.
  [[deprecated("use BuildOptions::stackless.hash_at_build")]] bool stackless_hash = false;

  /// The knobs of Builder::Hlbvh (and of Auto where it takes Hlbvh).
  struct Hlbvh {
    /// The clusters are the runs of Morton-sorted primitives whose codes share their top
    /// `cluster_bits` bits, i.e. the occupied cells of a grid of 2^cluster_bits cells over the
    /// centroid box (15: 32 x 32 x 32), the same cells for 30- and 63-bit codes. Each cluster's
    /// subtree is the Apetrei tree over its primitives; the levels above the clusters are built
    /// by binned SAH. More bits: more clusters, more SAH levels (a lower SAH cost) and a longer
    /// top-level build, whose work grows with the cluster count. 0 gives one cluster, i.e. the
    /// Apetrei tree; values above the code width act as the code width.
    unsigned cluster_bits = 15;
    /// With cluster_sah: where the scene has fewer than one cluster per 8 primitives at
    /// cluster_bits bits, the build takes the fewest more bits, up to this many (and the code
    /// width), that give at least that many (or the most bits where none does); one more
    /// kernel and host read find the counts of every prefix length at once.
    /// Stats::hlbvh.cluster_bits reports the bits used. At most cluster_bits: exactly
    /// cluster_bits. Plain HLBVH keeps cluster_bits.
    unsigned cluster_bits_max = 21;
    /// Bins per axis of each top-level SAH split, 2..32 (else Error, InvalidArgument). A node
    /// over m clusters uses min(top_bins, m). Cost: O(bins) per axis and node.
    unsigned top_bins = 32;
    /// A quality pass in place of the Apetrei subtrees. The top tree over the clusters is
    /// built first and the clusters laid out in its order; then every maximal top-level
    /// subtree of at most 32 primitives, and every larger cluster (cut into Morton runs of at
    /// most 64, which Stats::hlbvh.cluster_count counts), is rebuilt by one work-item from its
    /// primitives: a full SAH sweep over the three sorted orders, then the optimal SAH collapse
    /// of max_leaf_size, so leaves may merge primitives of several clusters. Cost: a lower SAH
    /// cost for a longer build (O(k^2) per run of k <= 64 primitives). Auto Morton bits keep 30
    /// bits for it, which costs quality where primitives coincide; off by default. With one
    /// cluster the tree is Apetrei's. refit() keeps the topology (Stats::hlbvh.top_depth counts
    /// the top levels above the subtrees).
    bool cluster_sah = false;
  } hlbvh;

  /// The knobs of Builder::Implicit (and of Auto where it takes Implicit).
  struct Implicit {
    /// Primitives per leaf, 0 (auto) or a power of two up to 64 (else Error,
    /// InvalidArgument). The leaves hold consecutive runs of that many sorted primitives (the
    /// last one fewer). 0 builds the tree of leaf size 1 and keeps the size among 1, 2, 4, 8,
    /// 16 with the lowest SAH cost (cT = cI = 1); the five costs come from that one build,
    /// since a larger leaf size's tree is a prefix of its memory, so auto costs the build of
    /// size 1. Stats::implicit.leaf_size reports the size used. About 2n / size stored boxes.
    unsigned leaf_size = 0;
    /// Store each box in 6 bytes instead of 24, its coordinates in 8 bits on an exact
    /// power-of-two grid over an ancestor 1 to 4 levels up (kernels/types.h), rounded outward,
    /// so no ray misses what it hits with exact boxes (the same hits, bit for bit). Saves about
    /// 40% of the tree's bytes at leaf size 1 and raises the SAH cost (of the stored boxes)
    /// slightly; costs a second build pass and a decode at every box test, so it traces slower.
    /// Off by default; take it where memory is short. Stats::implicit.quantized says whether
    /// it happened: a scene wider than about 3.39e38 on some axis keeps exact boxes.
    bool quantize = false;
  } implicit;

  /// What build() prepares for Traversal::Stackless.
  struct Stackless {
    /// When the perfect hash of Traversal::Stackless is made (Stats::stackless.hash_ms).
    /// false: by build() only where Traversal::Auto means Stackless (non-CPU devices),
    /// elsewhere by the first Stackless query on the tree, which then pays hash_ms once and
    /// updates Stats::stackless and bytes; a CPU caller who traces with Auto or Stack never
    /// pays it. true: by build() on every device (in build_ms), and width 0 then builds a
    /// binary tree; an explicit width 4 or 8 has no hash (Stats::stackless.fallback).
    /// Implicit trees need no hash.
    bool hash_at_build = false;
  } stackless;

  /// The knobs of the wide trees (width 4 and 8).
  struct Wide {
    /// Store each 8-wide node in 96 bytes instead of 224: its children's boxes quantised to 8
    /// bits per plane on a power-of-two grid over the node's box, rounded outward, so no ray
    /// misses what it hits with exact boxes (the same hits, bit for bit; Ylitie, Karras & Laine
    /// 2017). For devices where memory bandwidth rules: fewer bytes per node fetch, a decode
    /// per fetch, slightly looser boxes. Needs width 8 (Auto then takes 8; 4 or 2 is an Error).
    /// Stats::wide.compressed says whether it happened: a node whose grid would overflow the
    /// float range (an axis wider than 255 * 2^120, about 3.39e38, or a box whose grid passes
    /// FLT_MAX) keeps the tree uncompressed. Refit compresses the exact boxes again. Off by
    /// default.
    bool compress = false;
  } wide;
};

/// Per-ray traversal work, from the statistics variant of the traversal kernels.
struct TraversalCounters {
  std::uint32_t node_visits;     // internal nodes fetched
  std::uint32_t triangle_tests;  // ray/triangle tests
};

/// Options of trace() and occluded(), checked as BuildOptions are (before any work, also for
/// an empty query).
struct TraceOptions {
  /// The traversal kernel (see Traversal): Auto by default, Stack with the cpu kernel shape
  /// and Stackless with the gpu one. Stackless runs the Stack kernel on a tree where
  /// Bvh::Stats::stackless.fallback is set.
  Traversal traversal = Traversal::Auto;
  /// The visit of the Stack kernel over the binary trees of Apetrei and Hlbvh: 4 tests the
  /// up to four grandchildren of a node in one vector step and keeps a stack of (child, entry
  /// distance) pairs, 12 bytes per entry, so that a pop beyond the closest hit is dropped
  /// unread; 2 tests the two children, 4 bytes per entry. 0 (the default) takes 4 with the
  /// cpu kernel shape and 2 with the gpu one. Other values are an Error (InvalidArgument).
  /// Stackless over a binary tree follows it too (4: its 4-wide visit, 2: the binary one).
  /// Implicit trees have one visit, and wide trees (BuildOptions::width 4, 8) visit their own
  /// width (the value is still checked).
  unsigned stack_width = 0;
  /// Ray packets of the Stack kernel (see Packets): Auto by default.
  Packets packets = Packets::Auto;
  /// Work-group size of the traversal kernel; 0 picks the device default (or the tuning
  /// file's). A size above what the kernel runs (as for BuildOptions::local_size) is an Error
  /// of kind DeviceLimit naming this option and the limit; nothing is launched.
  std::size_t local_size = 0;
  /// When not null, the statistics variant of the kernel runs (a separate build of the
  /// kernel, on first use; the default variant has no counting code at all) and fills one entry
  /// per ray, resizing the vector.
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
  /// GPU of any platform, else the first CPU device (PoCL). A selector that matches nothing is
  /// an Error (InvalidArgument) listing the devices found.
  std::string device;
  /// Extra OpenCL C build options appended to every kernel build (e.g. "-DCLBVH_STATS=1").
  /// Part of the program cache key. A build they break is an Error of kind KernelBuild naming
  /// this option; a last word -I or -D without its argument is refused by the constructor
  /// (PoCL crashes on it).
  std::string build_options;
  /// Refuse device allocations above this many bytes, in addition to the device's own
  /// CL_DEVICE_MAX_MEM_ALLOC_SIZE (Error, OutOfMemory, before the allocation). 0 means the
  /// device limit only. Lets tests simulate a device with little memory.
  std::size_t max_alloc_bytes = 0;
  /// Device memory of destroyed Bvh objects that the Context keeps to reuse for the next
  /// allocation of exactly the same size (rebuilding a mesh, a frame of an animation): fresh
  /// memory costs page faults on first use, reused memory does not. The oldest buffers beyond
  /// this many bytes are freed; 0 keeps none.
  std::size_t buffer_pool_bytes = std::size_t{512} << 20;
  /// The per-device file of tuned work-group sizes that `clbvh tune` writes. Empty means
  /// $CLBVH_TUNING_FILE if set, else $XDG_CACHE_HOME/clbvh/<device>.tune, else
  /// ~/.cache/clbvh/<device>.tune. A missing file means the built-in defaults; a malformed
  /// one, or one tuned for another device, throws Error (InputFile) naming the file and line
  /// (format: host/tuning.hpp). Explicit sizes (BuildOptions::local_size,
  /// TraceOptions::local_size) still win over the file.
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

/// An OpenCL device with its queue, compiled kernels and reusable buffers. Construction
/// selects the device and reads the tuning file; each program is compiled on its first use and
/// cached for the Context's lifetime (PoCL also keeps compiled kernels on disk in
/// POCL_CACHE_DIR), so the first build() or trace() of a kind pays the compile. Not
/// thread-safe: use one Context per thread. Throws Error: Device when no OpenCL platform exists
/// (with a hint to install PoCL), InvalidArgument when the selector matches no device or an
/// option is malformed, InputFile for a malformed tuning file.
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
/// Bvh reports empty stats() and raises Error everywhere else. Destruction hands its device
/// memory to the Context's pool (ContextOptions::buffer_pool_bytes).
class Bvh {
 public:
  /// Figures of a build; every field is measured, none estimated. The figures every build has
  /// are flat; those of one builder or traversal are in its group, zero for the others. The
  /// fields that moved into the groups keep their old names for one release, [[deprecated]]
  /// (CHANGELOG.md), holding the same values as the new ones.
  struct Stats {
    std::size_t triangles = 0;           // primitives given
    std::size_t nodes = 0;               // reachable internal nodes (of `width` children)
    std::size_t leaves = 0;              // reachable leaves
    std::size_t depth = 0;               // internal nodes on the longest root-to-leaf path
    std::size_t bytes = 0;               // everything the BVH holds on the device
    double sah_cost = 0.0;               // (sum inner areas + sum leaf area * prims) / root area,
                                         // over the tree's nodes whatever its width
    double build_ms = 0.0;               // wall time of build(): mesh in, finished tree out
    Builder builder = Builder::Apetrei;  // the builder that ran (Auto resolved)
    unsigned morton_bits = 0;            // 30 or 63
    unsigned width = 0;                  // children per node: 2, 4 or 8 (BuildOptions::width)
    std::size_t duplicate_codes = 0;     // primitives whose 30-bit code repeats an earlier one
    /// Device time per stage, from OpenCL profiling events (ms); on a device whose profiling
    /// timestamps are unusable (Mesa 22.3's Rusticl) wall time instead, the queue finished at
    /// each stage boundary (`clbvh info`: "stage times"). The builders' SAH leaf collapse runs
    /// inside their kernels (its time is in build_ms); collapse_ms is the wide collapse
    /// (BuildOptions::width 4, 8, with its compression), 0 for binary trees.
    /// For Hlbvh, build_ms is the Apetrei kernel over the clusters and top_ms the rest.
    struct Stages {
      double upload_ms = 0, bounds_ms = 0, codes_ms = 0, sort_ms = 0, build_ms = 0, collapse_ms = 0;
      /// Hlbvh: finding the clusters, the binned-SAH top levels and their bottom-up boxes and
      /// figures (ms, device time); 0 for the other builders.
      double top_ms = 0;
    } stages;
    /// The smallest size an explicit BuildOptions::local_size was lowered to where a kernel's
    /// contract lowers it (see BuildOptions::local_size); 0 when none was lowered.
    std::size_t local_size_lowered = 0;

    /// Figures of the HLBVH clusters.
    struct Hlbvh {
      /// Clusters the primitives fell into (1 for the other builders, 0 for an empty mesh).
      std::size_t cluster_count = 0;
      /// The prefix bits of the clusters (BuildOptions::hlbvh.cluster_bits, or more with
      /// cluster_sah and cluster_bits_max; at most the Morton width); 0 for the other builders.
      unsigned cluster_bits = 0;
      /// Internal levels of the top tree over the clusters (0 with one cluster and for the
      /// other builders); `depth` counts them too.
      std::size_t top_depth = 0;
    } hlbvh;

    /// Figures of the implicit tree; zero for the other builders and for an empty mesh.
    struct Implicit {
      /// Primitives per leaf of the tree built (BuildOptions::implicit.leaf_size, or the size
      /// auto chose).
      unsigned leaf_size = 0;
      /// Whether the boxes are stored quantised (BuildOptions::implicit.quantize).
      bool quantized = false;
    } implicit;

    /// Figures of the wide trees (width 4 and 8).
    struct Wide {
      /// Whether the nodes are stored compressed (BuildOptions::wide.compress): false where
      /// some node's box has no grid within the float range, and from a refit on that moved a
      /// node there (the tree then keeps its full nodes). For a compressed tree, sah_cost is
      /// that of the decoded boxes, which rays see (at least the full tree's); the root box
      /// and the other figures are the exact ones.
      bool compressed = false;
    } wide;

    /// Figures of Traversal::Stackless's perfect hash.
    struct Stackless {
      /// Device time (ms) of building the key -> node perfect hash, at the end of build()
      /// (included in build_ms) or at the first Stackless query (see
      /// BuildOptions::stackless.hash_at_build; 0 until then): the keys of the internal nodes
      /// with two internal children (the only ones backtracking looks up) by a parallel
      /// top-down walk, then a two-level FKS hash (Fredman, Komlos & Szemeredi 1984): one
      /// bucket per two internal nodes, s^2 slots for a bucket of s >= 2 keys, the key of a
      /// one-key bucket in its head. O(n) expected work. 0 when no hash is built (a leaf root,
      /// an empty mesh, the fallback). refit() keeps the hash: the topology does not change.
      double hash_ms = 0.0;
      /// Device bytes of that hash, also counted in `bytes`: 8 per bucket and 4 per slot,
      /// about 6 per reachable internal node.
      std::size_t hash_bytes = 0;
      /// True when Traversal::Stackless runs the Stack kernel for this tree: a wide tree
      /// (BuildOptions::width 4, 8), depth > 63 (64-bit keys hold 63 levels), or, never
      /// expected, no perfect hash was found. The
      /// answers are the same either way; only the traversal state per ray differs.
      bool fallback = false;
    } stackless;

    /// Deprecated: implicit.leaf_size.
    [[deprecated("use Stats::implicit.leaf_size")]] unsigned implicit_leaf_size = 0;
    /// Deprecated: implicit.quantized.
    [[deprecated("use Stats::implicit.quantized")]] bool implicit_quantized = false;
    /// Deprecated: hlbvh.cluster_count.
    [[deprecated("use Stats::hlbvh.cluster_count")]] std::size_t cluster_count = 0;
    /// Deprecated: hlbvh.cluster_bits.
    [[deprecated("use Stats::hlbvh.cluster_bits")]] unsigned cluster_bits = 0;
    /// Deprecated: hlbvh.top_depth.
    [[deprecated("use Stats::hlbvh.top_depth")]] std::size_t top_depth = 0;
    /// Deprecated: stackless.hash_ms.
    [[deprecated("use Stats::stackless.hash_ms")]] double hash_ms = 0.0;
    /// Deprecated: stackless.hash_bytes.
    [[deprecated("use Stats::stackless.hash_bytes")]] std::size_t hash_bytes = 0;
    /// Deprecated: stackless.fallback.
    [[deprecated("use Stats::stackless.fallback")]] bool stackless_fallback = false;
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

/// Builds a BVH over `mesh` on the context's device. Validates the options, then the mesh (as
/// validate() does, while the device copies it). An empty mesh gives an empty BVH that every
/// ray misses. Cost: O(n) device work per stage (Stats::stages), a few host reads, and device
/// memory of Stats::bytes (taken from the Context's pool where a buffer of the same size is
/// free) plus scratch of the same order; the host keeps a copy of the triangles for refit().
/// Throws Error: InvalidArgument for a bad option or mesh, DeviceLimit for a local_size above a
/// kernel's limit or a scene above the loop limit of Mesa's llvmpipe (at most 32767 triangles
/// there), OutOfMemory for an allocation above the limits, KernelBuild or Device otherwise.
Bvh build(Context& context, const Mesh& mesh, const BuildOptions& options = {});

/// Recomputes the boxes of `bvh` on the device for moved vertices of the same triangles, keeping
/// its topology (and the Stackless hash): O(n), cheaper than build(), but the SAH cost of the
/// refitted tree grows as the motion scrambles the primitives. Throws Error (InvalidArgument)
/// when the vertex count differs or a vertex is not finite.
void refit(Context& context, Bvh& bvh, std::span<const glm::vec3> vertices);

/// The closest hit of every ray (prim == kMiss where nothing is hit), bit for bit the
/// brute-force oracle's (Woop, Benthin & Wald 2013 watertight test; ties at equal t go to the
/// smaller triangle index). On a device without single-precision denormals (CL_FP_DENORM) ray
/// components below 2^-126 count as zeros. Cost: uploads the rays, one kernel launch, reads the
/// hits back (48 bytes of transfer per ray); work per ray grows with the tree's depth. Throws
/// Error: InvalidArgument for a bad option, a Bvh of another Context or more than 2^32 - 1
/// rays; DeviceLimit for a local_size above the kernel's limit; OutOfMemory, KernelBuild or
/// Device as build() does.
std::vector<Hit> trace(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                       const TraceOptions& options = {});

/// 1 for every ray that hits anything in [tmin, tmax], else 0 (any-hit, each ray stopping at
/// its first hit). Cost and errors as trace(), with 33 bytes of transfer per ray.
std::vector<std::uint8_t> occluded(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                                   const TraceOptions& options = {});

/// trace() and occluded() into the caller's memory (`out` holds one entry per ray, else
/// Error, InvalidArgument), for callers that trace every frame and keep their result buffers.
void trace_into(Context& context, const Bvh& bvh, std::span<const Ray> rays, std::span<Hit> out,
                const TraceOptions& options = {});
void occluded_into(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                   std::span<std::uint8_t> out, const TraceOptions& options = {});

/// A multi-line report of every OpenCL platform and device on this machine, which one a
/// default Context would choose and why. Used by `clbvh info`. Creates no Context.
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

#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

// `clbvh bench sort`: the device radix sort against std::sort and std::stable_sort of the same
// pairs, one JSON line per configuration.
#include "benchmarks/sort_bench.hpp"

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <iostream>
#include <numeric>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "benchmarks/measure.hpp"
#include "clbvh/clbvh.hpp"
#include "host/radix_sort.hpp"
#include "lib/random.hpp"

namespace clbvh::bench {
namespace {

using detail::Buffer;
using detail::ContextImpl;
using detail::RadixSorter;
using detail::SortConfig;
using detail::SortVariant;

struct Options {
  bool quick = false;
  std::vector<std::size_t> sizes;
  std::vector<unsigned> key_bits;
  std::vector<SortVariant> variants;
  int runs = 5;
};

// `s` as a JSON string, quotes included.
std::string json_string(const std::string& s) { return '"' + json_escape(s) + '"'; }

// Host baselines and the reference result for one set of pairs.
template <class Key>
struct HostResult {
  double sort_ms = 0;
  double stable_sort_ms = 0;
  std::vector<std::pair<Key, std::uint32_t>> expected;  // std::stable_sort by key
};

template <class Key>
HostResult<Key> run_host(const std::vector<std::pair<Key, std::uint32_t>>& pairs, int runs) {
  auto by_key = [](const auto& a, const auto& b) { return a.first < b.first; };
  HostResult<Key> r;
  std::vector<double> sort_ms, stable_ms;
  std::vector<std::pair<Key, std::uint32_t>> work;
  for (int i = 0; i <= runs; ++i) {  // run 0 warms up (and touches `work` for the first time)
    work = pairs;
    auto start = Clock::now();
    std::sort(work.begin(), work.end(), by_key);
    if (i > 0) sort_ms.push_back(ms_since(start));
    work = pairs;
    start = Clock::now();
    std::stable_sort(work.begin(), work.end(), by_key);
    if (i > 0) stable_ms.push_back(ms_since(start));
  }
  r.sort_ms = median(sort_ms);
  r.stable_sort_ms = median(stable_ms);
  r.expected = std::move(work);
  return r;
}

struct DeviceTiming {
  double ms = 0;
  double min_ms = 0;
  bool correct = false;
};

// One configuration: a warm-up sort that is also checked, then `runs` timed sorts. Before each,
// the unsorted pairs are copied on the device from `original_*` (not timed).
template <class Key>
DeviceTiming run_device(ContextImpl& ctx, RadixSorter& sorter, const Buffer& original_keys,
                        const Buffer& original_values, Buffer& keys, Buffer& values,
                        const HostResult<Key>& host, const SortConfig& config, int runs) {
  const std::size_t n = host.expected.size();
  constexpr unsigned key_bits = sizeof(Key) * 8;
  auto restore = [&] {
    auto& q = ctx.queue();
    detail::check(q.enqueueCopyBuffer(original_keys.mem, keys.mem, 0, 0, n * sizeof(Key)),
                  "clEnqueueCopyBuffer", "restoring the unsorted keys");
    detail::check(q.enqueueCopyBuffer(original_values.mem, values.mem, 0, 0, n * 4),
                  "clEnqueueCopyBuffer", "restoring the unsorted values");
    ctx.finish("restoring the unsorted pairs");
  };
  DeviceTiming t;
  restore();
  sorter.sort(ctx, keys, values, n, key_bits, key_bits, config);
  ctx.finish("sorting (warm-up)");
  const auto got_keys = ctx.download<Key>(keys, n, "sorted keys");
  const auto got_values = ctx.download<std::uint32_t>(values, n, "sorted values");
  t.correct = true;
  for (std::size_t i = 0; i < n && t.correct; ++i) {
    t.correct = got_keys[i] == host.expected[i].first && got_values[i] == host.expected[i].second;
  }
  std::vector<double> times;
  for (int i = 0; i < runs; ++i) {
    restore();
    const auto start = Clock::now();
    sorter.sort(ctx, keys, values, n, key_bits, key_bits, config);
    ctx.finish("sorting");
    times.push_back(ms_since(start));
  }
  t.ms = median(times);
  t.min_ms = *std::min_element(times.begin(), times.end());
  return t;
}

SortConfig config_of(SortVariant variant, unsigned bits, std::size_t local, std::size_t blocks,
                     std::size_t split_min_count = 0) {
  SortConfig c;
  c.variant = variant;
  c.bits_per_pass = bits;
  c.local = local;
  c.blocks = blocks;
  c.split_min_count = split_min_count;
  return c;
}

constexpr std::size_t kNeverSplit = ~std::size_t{0};

// The configurations measured per (n, key width) and variant; 0 fields mean the default.
std::vector<SortConfig> configs_for(SortVariant variant, bool quick, std::size_t n) {
  std::vector<SortConfig> out;
  if (variant == SortVariant::Cpu) {
    out.push_back(config_of(variant, 0, 0, 0));
    if (quick) return out;
    out.push_back(config_of(variant, 0, 0, 0, 1));            // always split by the top digit
    out.push_back(config_of(variant, 0, 0, 0, kNeverSplit));  // plain LSD passes only
    out.push_back(config_of(variant, 4, 0, 0));
    for (std::size_t blocks : {2, 4, 8, 32, 64, 256}) {
      out.push_back(config_of(variant, 8, 0, blocks));
    }
    for (std::size_t local : {2, 8}) out.push_back(config_of(variant, 8, local, 0));
    return out;
  }
  // Each Gpu-shaped sort of 2^23 pairs takes 1-3 s on PoCL: the quick run skips them.
  if (quick && n > (std::size_t{1} << 20)) return out;
  out.push_back(config_of(variant, 0, 0, 0));
  if (quick) return out;
  out.push_back(config_of(variant, 8, 0, 0));
  if (n <= (std::size_t{1} << 20)) {
    for (std::size_t local : {64, 256}) out.push_back(config_of(variant, 4, local, 0));
    out.push_back(config_of(variant, 4, 0, 8));
  }
  return out;
}

template <class Key>
void bench_size(Context& context, const Options& opt, std::size_t n, std::uint64_t seed) {
  ContextImpl& ctx = context.impl();
  constexpr unsigned key_bits = sizeof(Key) * 8;
  std::cerr << "[sort bench] n=" << n << " key_bits=" << key_bits << ": host sorts...\n";
  std::vector<std::pair<Key, std::uint32_t>> pairs(n);
  detail::Pcg32 rng(seed);
  for (std::size_t i = 0; i < n; ++i) {
    Key k = rng.next_u32();
    if constexpr (sizeof(Key) == 8) k = (k << 32) | rng.next_u32();
    pairs[i] = {k, static_cast<std::uint32_t>(i)};
  }
  const HostResult<Key> host = run_host(pairs, opt.runs);
  std::cerr << "[sort bench]   std::sort " << host.sort_ms << " ms, std::stable_sort "
            << host.stable_sort_ms << " ms\n";

  std::vector<Key> keys(n);
  std::vector<std::uint32_t> values(n);
  for (std::size_t i = 0; i < n; ++i) {
    keys[i] = pairs[i].first;
    values[i] = pairs[i].second;
  }
  Buffer original_keys, original_values, work_keys, work_values;
  ctx.upload(original_keys, std::span<const Key>(keys), "benchmark keys");
  ctx.upload(original_values, std::span<const std::uint32_t>(values), "benchmark values");
  ctx.ensure(work_keys, n * sizeof(Key), "benchmark keys");
  ctx.ensure(work_values, n * sizeof(std::uint32_t), "benchmark values");

  RadixSorter sorter;
  for (SortVariant variant : opt.variants) {
    for (const SortConfig& config : configs_for(variant, opt.quick, n)) {
      const auto plan = RadixSorter::plan(ctx, key_bits, config);
      const DeviceTiming t = run_device<Key>(ctx, sorter, original_keys, original_values, work_keys,
                                             work_values, host, config, opt.runs);
      const bool cpu = plan.variant == SortVariant::Cpu;
      // Whether the Cpu shape sorted in one work-item, or split by the top digit (random keys
      // never make it fall back).
      const bool small = cpu && n < plan.small_below;
      const bool split =
          cpu && !small && n >= plan.split_min_count && key_bits > plan.bits_per_pass;
      std::ostringstream line;
      line << "{\"stage\":\"sort\",\"device\":" << json_string(context.device_name())
           << ",\"variant\":\"" << (cpu ? "cpu" : "gpu") << "\",\"n\":" << n
           << ",\"key_bits\":" << key_bits << ",\"bits_per_pass\":" << plan.bits_per_pass
           << ",\"wg\":" << plan.local << ",\"blocks\":" << plan.blocks
           << ",\"small\":" << (small ? "true" : "false")
           << ",\"split\":" << (split ? "true" : "false") << ",\"default\":"
           << (config.bits_per_pass == 0 && config.local == 0 && config.blocks == 0 &&
                       config.split_min_count == 0
                   ? "true"
                   : "false")
           << ",\"runs\":" << opt.runs << ",\"ms\":" << t.ms << ",\"min_ms\":" << t.min_ms
           << ",\"mkeys_s\":" << static_cast<double>(n) / (t.ms * 1e3)
           << ",\"std_sort_ms\":" << host.sort_ms
           << ",\"std_stable_sort_ms\":" << host.stable_sort_ms
           << ",\"speedup_vs_stable_sort\":" << host.stable_sort_ms / t.ms
           << ",\"speedup_vs_sort\":" << host.sort_ms / t.ms
           << ",\"correct\":" << (t.correct ? "true" : "false") << "}";
      std::cout << line.str() << std::endl;
      std::cerr << "[sort bench]   " << (cpu ? "cpu" : "gpu") << " bits=" << plan.bits_per_pass
                << " wg=" << plan.local << " blocks=" << plan.blocks << (split ? " split" : "")
                << ": " << t.ms << " ms (" << host.stable_sort_ms / t.ms << "x std::stable_sort)"
                << (t.correct ? "" : "  WRONG RESULT") << "\n";
    }
  }
}

bool parse(const std::vector<std::string>& args, Options& opt) {
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string* {
      if (i + 1 >= args.size()) {
        std::cerr << "clbvh bench sort: " << a << " needs a value\n";
        return nullptr;
      }
      return &args[++i];
    };
    try {
      if (a == "--quick") {
        opt.quick = true;
      } else if (a == "--n") {
        const std::string* v = value();
        if (v == nullptr) return false;
        const auto n = std::stoull(*v);
        if (n < 2) throw std::invalid_argument("n");
        opt.sizes.push_back(static_cast<std::size_t>(n));
      } else if (a == "--key-bits") {
        const std::string* v = value();
        if (v == nullptr) return false;
        if (*v != "32" && *v != "64") throw std::invalid_argument("key bits");
        opt.key_bits.push_back(*v == "32" ? 32u : 64u);
      } else if (a == "--variant") {
        const std::string* v = value();
        if (v == nullptr) return false;
        if (*v != "cpu" && *v != "gpu") throw std::invalid_argument("variant");
        opt.variants.push_back(*v == "cpu" ? SortVariant::Cpu : SortVariant::Gpu);
      } else if (a == "--runs") {
        const std::string* v = value();
        if (v == nullptr) return false;
        opt.runs = std::stoi(*v);
        if (opt.runs < 1) throw std::invalid_argument("runs");
      } else {
        std::cerr << "clbvh bench sort: unknown option '" << a << "'\n";
        return false;
      }
    } catch (const std::logic_error&) {
      std::cerr << "clbvh bench sort: bad value for " << a << "\n";
      return false;
    }
  }
  return true;
}

}  // namespace

int run_sort_bench(const std::vector<std::string>& args) {
  Options opt;
  if (!parse(args, opt)) {
    std::cerr << "usage: clbvh bench sort [--quick] [--n N]... [--key-bits 32|64]... "
                 "[--variant cpu|gpu]... [--runs R]\n";
    return 2;
  }
  if (opt.sizes.empty()) opt.sizes = {std::size_t{1} << 20, std::size_t{1} << 23};
  if (opt.key_bits.empty()) opt.key_bits = {32, 64};
  if (opt.variants.empty()) opt.variants = {SortVariant::Cpu, SortVariant::Gpu};

  Context context;
  std::cerr << "[sort bench] device: " << context.device_name() << " (" << context.platform_name()
            << "; " << context.selection_reason() << ")\n";
  std::uint64_t seed = 1;
  for (std::size_t n : opt.sizes) {
    for (unsigned bits : opt.key_bits) {
      // The quick run skips the slowest host baseline: 64-bit keys at 2^23.
      if (opt.quick && bits == 64 && n > (std::size_t{1} << 20) && opt.key_bits.size() > 1)
        continue;
      if (bits == 32) {
        bench_size<std::uint32_t>(context, opt, n, seed++);
      } else {
        bench_size<std::uint64_t>(context, opt, n, seed++);
      }
    }
  }
  return 0;
}

}  // namespace clbvh::bench

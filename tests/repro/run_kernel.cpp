// Runs the kernel `k(__global uint* out, uint n)` of a .cl file on the first device whose name
// contains DEVICE, `out` zeroed (FILL=1: filled with all ones by clEnqueueFillBuffer; WRITE_AT=i:
// then out[i] = n written from the host by clEnqueueWriteBuffer, one uint at byte offset 4 i),
// and prints out[0..global).
//   g++ -std=c++17 run_kernel.cpp -o run_kernel -lOpenCL
//   RUSTICL_ENABLE=llvmpipe ./run_kernel rusticl_mem_fence_loop.cl llvmpipe 16 16 5
#define CL_TARGET_OPENCL_VERSION 120
#include <CL/cl.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  if (argc < 6) {
    std::fprintf(stderr, "usage: run_kernel FILE.cl DEVICE GLOBAL LOCAL N\n");
    return 2;
  }
  std::ifstream file(argv[1]);
  std::stringstream text;
  text << file.rdbuf();
  const std::string source = text.str();
  size_t global = std::strtoul(argv[3], nullptr, 10), local = std::strtoul(argv[4], nullptr, 10);
  cl_uint n = std::strtoul(argv[5], nullptr, 10);
  cl_platform_id platforms[8];
  cl_uint platform_count = 0;
  clGetPlatformIDs(8, platforms, &platform_count);
  cl_device_id device = nullptr;
  for (cl_uint p = 0; p < platform_count && !device; ++p) {
    cl_device_id devices[8];
    cl_uint device_count = 0;
    if (clGetDeviceIDs(platforms[p], CL_DEVICE_TYPE_ALL, 8, devices, &device_count)) continue;
    for (cl_uint d = 0; d < device_count && !device; ++d) {
      char name[256];
      clGetDeviceInfo(devices[d], CL_DEVICE_NAME, sizeof name, name, nullptr);
      if (std::strstr(name, argv[2])) device = devices[d];
    }
  }
  if (!device) {
    std::fprintf(stderr, "no device named *%s*\n", argv[2]);
    return 1;
  }
  cl_int code = CL_SUCCESS;
  cl_context context = clCreateContext(nullptr, 1, &device, nullptr, nullptr, &code);
  cl_command_queue queue = clCreateCommandQueue(context, device, 0, &code);
  const char* text_ptr = source.c_str();
  cl_program program = clCreateProgramWithSource(context, 1, &text_ptr, nullptr, &code);
  if (clBuildProgram(program, 1, &device, "-cl-std=CL1.2", nullptr, nullptr) != CL_SUCCESS) {
    std::vector<char> log(1 << 16);
    clGetProgramBuildInfo(program, device, CL_PROGRAM_BUILD_LOG, log.size(), log.data(), nullptr);
    std::fprintf(stderr, "%s\n", log.data());
    return 1;
  }
  cl_kernel kernel = clCreateKernel(program, "k", &code);
  std::vector<cl_uint> out(global, 0);
  cl_mem buffer = clCreateBuffer(context, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR,
                                 out.size() * sizeof(cl_uint), out.data(), &code);
  if (std::getenv("FILL")) {
    const cl_uint ones = 0xFFFFFFFFu;
    clEnqueueFillBuffer(queue, buffer, &ones, sizeof ones, 0, out.size() * sizeof(cl_uint), 0,
                        nullptr, nullptr);
  }
  if (const char* at = std::getenv("WRITE_AT")) {
    clEnqueueWriteBuffer(queue, buffer, CL_TRUE, std::strtoul(at, nullptr, 10) * sizeof(cl_uint),
                         sizeof n, &n, 0, nullptr, nullptr);
  }
  clSetKernelArg(kernel, 0, sizeof buffer, &buffer);
  clSetKernelArg(kernel, 1, sizeof n, &n);
  code = clEnqueueNDRangeKernel(queue, kernel, 1, nullptr, &global, &local, 0, nullptr, nullptr);
  if (code != CL_SUCCESS) {
    std::fprintf(stderr, "clEnqueueNDRangeKernel: %d\n", code);
    return 1;
  }
  clEnqueueReadBuffer(queue, buffer, CL_TRUE, 0, out.size() * sizeof(cl_uint), out.data(), 0,
                      nullptr, nullptr);
  for (cl_uint v : out) std::printf("%u ", v);
  std::printf("\n");
  return 0;
}

// An outside program written against the installed package only.
#include <clbvh/clbvh.hpp>

#include <iostream>

int main() {
  try {
    const clbvh::Mesh mesh = clbvh::parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "inline");
    clbvh::validate(mesh);
    clbvh::Context context;
    std::cout << "clbvh " << clbvh::version() << " on " << context.device_name() << ": "
              << mesh.triangles.size() << " triangle(s)\n";
    return mesh.triangles.size() == 1 ? 0 : 1;
  } catch (const clbvh::Error& e) {
    std::cerr << "consumer: " << e.what() << "\n";
    return 1;
  }
}

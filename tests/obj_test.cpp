// load_obj and parse_obj: what they read, and every input they must refuse with name:line.
#include <gtest/gtest.h>
#include <unistd.h>
#include <zlib.h>

#include <clbvh/clbvh.hpp>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <string_view>
#include <vector>

namespace {

using clbvh::Error;
using clbvh::Mesh;
using clbvh::parse_obj;

/// The message parse_obj throws for `text`, or "" when it does not throw.
std::string error_of(std::string_view text, const std::string& name = "test.obj") {
  try {
    parse_obj(text, name);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

/// Expects parse_obj to throw an Error that starts with `where` ("test.obj:3: ") and contains
/// `what`.
void expect_error(std::string_view text, const std::string& where, const std::string& what) {
  const std::string message = error_of(text);
  EXPECT_EQ(message.rfind(where, 0), 0u) << "message: " << message;
  EXPECT_NE(message.find(what), std::string::npos) << "message: " << message;
}

std::vector<glm::uvec3> triangles_of(std::string_view text) { return parse_obj(text).triangles; }

TEST(Obj, EmptyTextIsEmptyMesh) {
  const Mesh mesh = parse_obj("");
  EXPECT_TRUE(mesh.vertices.empty());
  EXPECT_TRUE(mesh.triangles.empty());
  EXPECT_TRUE(parse_obj("\n\n# only a comment\n   \n").vertices.empty());
}

TEST(Obj, SingleTriangle) {
  const Mesh mesh = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  ASSERT_EQ(mesh.vertices.size(), 3u);
  EXPECT_EQ(mesh.vertices[1], glm::vec3(1, 0, 0));
  ASSERT_EQ(mesh.triangles.size(), 1u);
  EXPECT_EQ(mesh.triangles[0], glm::uvec3(0, 1, 2));
}

TEST(Obj, NumberSpellings) {
  const Mesh mesh = parse_obj(
      "v -1.5 +2.25 .5\nv 1e2 -3E-1 7.\nv 0.000001 1e-50 -0\nv 1 2 3 1.0\n"
      "v 1 2 3 0.5 0.25 1\n");
  ASSERT_EQ(mesh.vertices.size(), 5u);
  EXPECT_EQ(mesh.vertices[0], glm::vec3(-1.5f, 2.25f, 0.5f));
  EXPECT_EQ(mesh.vertices[1], glm::vec3(100.0f, -0.3f, 7.0f));
  EXPECT_EQ(mesh.vertices[2].x, 0.000001f);
  EXPECT_EQ(mesh.vertices[2].y, 0.0f);
  EXPECT_TRUE(std::signbit(mesh.vertices[2].z));
  EXPECT_EQ(mesh.vertices[3], glm::vec3(1, 2, 3));  // w ignored
  EXPECT_EQ(mesh.vertices[4], glm::vec3(1, 2, 3));  // colour ignored
}

TEST(Obj, VerticesKeptAsGiven) {
  // Duplicates and unreferenced vertices stay, in file order.
  const Mesh mesh = parse_obj("v 5 5 5\nv 0 0 0\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 2 4 5\n");
  ASSERT_EQ(mesh.vertices.size(), 5u);
  EXPECT_EQ(mesh.vertices[0], glm::vec3(5, 5, 5));
  EXPECT_EQ(mesh.triangles[0], glm::uvec3(1, 3, 4));
}

TEST(Obj, QuadIsFanned) {
  EXPECT_EQ(triangles_of("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"),
            (std::vector<glm::uvec3>{{0, 1, 2}, {0, 2, 3}}));
  // A quad whose other diagonal is shorter is still split at the first vertex.
  EXPECT_EQ(triangles_of("v 0 0 0\nv 10 0 0\nv 10 1 0\nv 0 1 0\nf 2 3 4 1\n"),
            (std::vector<glm::uvec3>{{1, 2, 3}, {1, 3, 0}}));
}

TEST(Obj, PentagonIsFanned) {
  EXPECT_EQ(triangles_of("v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nf 1 2 3 4 5\n"),
            (std::vector<glm::uvec3>{{0, 1, 2}, {0, 2, 3}, {0, 3, 4}}));
}

TEST(Obj, CollinearPolygonKeepsAllTriangles) {
  // Ear clipping gives up on polygons like this; a fan keeps every triangle.
  std::string text;
  for (int i = 0; i < 6; ++i) text += "v " + std::to_string(i) + " 0 0\n";
  text += "f 1 2 3 4 5 6\n";
  EXPECT_EQ(triangles_of(text).size(), 4u);
}

TEST(Obj, FaceWithThreeHundredVertices) {
  // tinyobjloader stores face sizes in an unsigned char.
  std::string text;
  std::string face = "f";
  for (int i = 0; i < 300; ++i) {
    text += "v " + std::to_string(std::cos(i * 0.02)) + " " + std::to_string(std::sin(i * 0.02)) +
            " 0\n";
    face.append(" ").append(std::to_string(i + 1));  // not " " + s: GCC 12 -Wrestrict
  }
  text += face + "\nf 1 2 3\n";
  const std::vector<glm::uvec3> tris = triangles_of(text);
  ASSERT_EQ(tris.size(), 299u);
  EXPECT_EQ(tris[297], glm::uvec3(0, 298, 299));
  EXPECT_EQ(tris[298], glm::uvec3(0, 1, 2));
}

TEST(Obj, NegativeIndices) {
  EXPECT_EQ(triangles_of("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 1 1 0\nf -3 -2 -1\n"),
            (std::vector<glm::uvec3>{{0, 1, 2}, {1, 2, 3}}));
  // Mixed with positive and slash forms.
  EXPECT_EQ(triangles_of("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 -2/-1 +3/1\n"),
            (std::vector<glm::uvec3>{{0, 1, 2}}));
}

TEST(Obj, ForwardReference) {
  EXPECT_EQ(triangles_of("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"),
            (std::vector<glm::uvec3>{{0, 1, 2}}));
}

TEST(Obj, SlashForms) {
  const std::string text =
      "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\n"
      "f 1/2/3 2//3 3/1\n"
      "f 1/1/1 2/2/2 3/3/3\n"
      "f 3//1 2//2 1//3\n";
  EXPECT_EQ(triangles_of(text), (std::vector<glm::uvec3>{{0, 1, 2}, {0, 1, 2}, {2, 1, 0}}));
}

TEST(Obj, CrlfAndLoneCrLineEndings) {
  EXPECT_EQ(triangles_of("v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nf 1 2 3\r\n").size(), 1u);
  EXPECT_EQ(triangles_of("v 0 0 0\rv 1 0 0\rv 0 1 0\rf 1 2 3").size(), 1u);
  // Line numbers count CRLF as one line end.
  expect_error("v 0 0 0\r\nv 1 0 0\r\nv x 1 0\r\n", "test.obj:3: ", "malformed number 'x'");
}

TEST(Obj, NoFinalNewline) {
  const Mesh mesh = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 2.5\nf 1 2 3");
  ASSERT_EQ(mesh.triangles.size(), 1u);
  EXPECT_EQ(mesh.vertices[2].z, 2.5f);
}

TEST(Obj, CommentsAndIgnoredStatements) {
  const std::string text =
      "# a comment\n"
      "mtllib missing.mtl\n"
      "o thing\n"
      "g group one\n"
      "usemtl nowhere\n"
      "s 1\n"
      "  \tv 0 0 0   # trailing comment\n"
      "v 1 0 0\n"
      "v 0 1 0#not-a-comment-start-but-fine-here\n";
  // "0#..." starts no comment, so that vertex is malformed.
  expect_error(text, "test.obj:9: ", "malformed number");
  const Mesh mesh = parse_obj(
      "# c\nmtllib missing.mtl\no a\ng g1\nusemtl m\ns off\nv 0 0 0 # c\nv 1 0 0\nv 0 1 0\n"
      "l 1 2\np 1\nvp 0.5\nf 1 2 3 # a face\n# end");
  EXPECT_EQ(mesh.vertices.size(), 3u);
  EXPECT_EQ(mesh.triangles.size(), 1u);
}

TEST(Obj, BrokenIgnoredStatementsDoNotFail) {
  // tinyobjloader fails on "l 0"; lines are ignored and never reach it.
  EXPECT_EQ(triangles_of("v 0 0 0\nv 1 0 0\nv 0 1 0\nl 0 99999999999\np 0\nf 1 2 3\n").size(), 1u);
}

TEST(Obj, NulByteEndsLine) {
  constexpr char kText[] = "v 0 0 0\nv 1 0 0\0 junk\nv 0 1 0\nf 1 2 3\n";
  const std::string text(kText, sizeof kText - 1);
  EXPECT_EQ(parse_obj(text).triangles.size(), 1u);
}

TEST(Obj, MalformedNumberInVertex) {
  expect_error("v 0 0 0\nv 1 zero 0\n", "test.obj:2: ", "malformed number 'zero'");
  expect_error("v 1.5x 0 0\n", "test.obj:1: ", "malformed number '1.5x'");
  expect_error("v 1e 0 0\n", "test.obj:1: ", "malformed number '1e'");
  expect_error("v . 0 0\n", "test.obj:1: ", "malformed number '.'");
  expect_error("v - 0 0\n", "test.obj:1: ", "malformed number '-'");
  expect_error("v 1,5 0 0\n", "test.obj:1: ", "malformed number '1,5'");
  expect_error("v 0x10 0 0\n", "test.obj:1: ", "malformed number '0x10'");
  expect_error("v 1 2 3 red\n", "test.obj:1: ", "malformed number 'red'");
  expect_error("v \x01\xff 0 0\n", "test.obj:1: ", "malformed number '\\x01\\xff'");
}

TEST(Obj, MissingCoordinates) {
  expect_error("v 1 2\n", "test.obj:1: ", "needs 3 coordinates, this one has 2");
  expect_error("\n\nv\n", "test.obj:3: ", "needs 3 coordinates, this one has 0");
}

TEST(Obj, NanOrInfiniteCoordinate) {
  expect_error("v nan 0 0\n", "test.obj:1: ", "non-finite coordinate 'nan'");
  expect_error("v 0 -inf 0\n", "test.obj:1: ", "non-finite coordinate '-inf'");
  expect_error("v 0 0 Infinity\n", "test.obj:1: ", "non-finite coordinate");
  expect_error("v 1.#INF 0 0\n", "test.obj:1: ", "non-finite coordinate '1.#INF'");
  expect_error("v -1.#IND 0 0\n", "test.obj:1: ", "non-finite coordinate");
  expect_error("v 1e39 0 0\n", "test.obj:1: ", "non-finite coordinate '1e39'");
  expect_error("v 0 0 -4e38\n", "test.obj:1: ", "non-finite coordinate");
  expect_error("v 1e99999999999999999999 0 0\n", "test.obj:1: ", "non-finite coordinate");
  // The largest float and the underflow side are fine.
  const Mesh mesh = parse_obj("v 3.4028235e38 1e-99999999999999999999 1e-45\n");
  EXPECT_EQ(mesh.vertices[0].x, 3.4028235e38f);
  EXPECT_EQ(mesh.vertices[0].y, 0.0f);
}

TEST(Obj, ZeroWithHugeExponent) {
  // Finite by our own reading, but tinyobjloader computes 0 * 5^500 = NaN (of either sign):
  // still refused.
  expect_error("v 1 1 1\nv 0e500 0 0\n", "test.obj:2: ", "nan, 0, 0), not finite");
  EXPECT_EQ(parse_obj("v 0e300 1e-300 0\n").vertices[0], glm::vec3(0.0f));
}

TEST(Obj, FaceIndexZero) {
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "test.obj:4: ", "vertex index 0");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/0 2 3\n",
               "test.obj:4: ", "texture coordinate index 0");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//0 2 3\n", "test.obj:4: ", "normal index 0");
}

TEST(Obj, FaceIndexPastLastVertex) {
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
               "test.obj:4: ", "vertex index 4 is out of range (the file has 3 vertices)");
}

TEST(Obj, NegativeIndexBeforeFirstVertex) {
  expect_error("v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n", "test.obj:3: ",
               "relative vertex index -3 reaches before the first vertex (2 vertices so far)");
}

TEST(Obj, HugeIndex) {
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999999\n",
               "test.obj:4: ", "out of range");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4294967297\n", "test.obj:4: ", "out of range");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -2147483649\n",
               "test.obj:4: ", "reaches before the first vertex");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3/99999999999\n",
               "test.obj:4: ", "texture coordinate index 99999999999 is out of range");
}

TEST(Obj, MalformedFaceVertex) {
  const std::string v3 = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
  expect_error(v3 + "f 1 2 x\n", "test.obj:4: ", "malformed face vertex 'x'");
  expect_error(v3 + "f 1 2 3.0\n", "test.obj:4: ", "malformed face vertex '3.0'");
  expect_error(v3 + "f 1 2 3/\n", "test.obj:4: ", "malformed face vertex '3/'");
  expect_error(v3 + "f 1 2 3//\n", "test.obj:4: ", "malformed face vertex '3//'");
  expect_error(v3 + "f 1 2 /3\n", "test.obj:4: ", "malformed face vertex '/3'");
  expect_error(v3 + "f 1 2 3/1/1/1\n", "test.obj:4: ", "malformed face vertex '3/1/1/1'");
  expect_error(v3 + "f 1 2 3/a\n", "test.obj:4: ", "malformed face vertex '3/a'");
}

TEST(Obj, FaceWithTwoVertices) {
  expect_error("v 0 0 0\nv 1 0 0\nf 1 2\n",
               "test.obj:3: ", "a face needs at least 3 vertices, this one has 2");
  expect_error("v 0 0 0\nf\n", "test.obj:2: ", "this one has 0");
  expect_error("v 0 0 0\nf 1 # 2 3\n", "test.obj:2: ", "this one has 1");
}

TEST(Obj, FirstErrorWins) {
  expect_error("v 0 0 0\nf 1 2 3\nv x 0 0\n", "test.obj:2: ", "out of range");
}

TEST(Obj, NameAppearsInMessage) {
  const std::string message = error_of("v a b c\n", "scenes/room.obj");
  EXPECT_EQ(message.rfind("scenes/room.obj:1: ", 0), 0u) << message;
  EXPECT_EQ(error_of("v a b c\n", "<memory>").rfind("<memory>:1: ", 0), 0u);
}

TEST(Obj, ArbitraryBytesNeverCrash) {
  // A little deterministic fuzzing; tests/fuzz/obj_fuzz.cpp does the real thing.
  std::uint32_t state = 12345;
  const auto next = [&state] {
    state = state * 1664525u + 1013904223u;
    return state >> 24;
  };
  std::string alphabet = "vf 0123456789-+./eE#\n\r\tnaix";
  alphabet.push_back('\0');
  for (int round = 0; round < 3000; ++round) {
    std::string text = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    const std::uint32_t length = next() % 64;
    for (std::uint32_t i = 0; i < length; ++i) {
      text += round % 2 ? static_cast<char>(next()) : alphabet[next() % alphabet.size()];
    }
    try {
      const Mesh mesh = parse_obj(text);
      EXPECT_NO_THROW(clbvh::validate(mesh));
    } catch (const Error&) {
    }
  }
}

class ObjFile : public testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        std::filesystem::temp_directory_path() / ("clbvh_obj_test_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::string write(const std::string& name, const std::string& text) {
    const std::filesystem::path path = dir_ / name;
    std::ofstream(path, std::ios::binary) << text;
    return path.string();
  }

  /// `text` gzip-compressed into dir_/name, as gzip(1) writes it.
  std::string write_gzip(const std::string& name, const std::string& text) {
    const std::filesystem::path path = dir_ / name;
    gzFile file = gzopen(path.c_str(), "wb9");
    EXPECT_NE(file, nullptr);
    EXPECT_EQ(gzwrite(file, text.data(), static_cast<unsigned>(text.size())),
              static_cast<int>(text.size()));
    EXPECT_EQ(gzclose(file), Z_OK);
    return path.string();
  }

  std::filesystem::path dir_;
};

TEST_F(ObjFile, SmallCubeFile) {
  // A unit cube as an exporter writes it: header, mtllib (missing), groups, normals,
  // texture coordinates, quads in v/vt/vn form, CRLF line ends.
  const std::string text =
      "# Blender v2.79 OBJ File: ''\r\n"
      "mtllib cube.mtl\r\n"
      "o Cube\r\n"
      "v 1.000000 -1.000000 -1.000000\r\n"
      "v 1.000000 -1.000000 1.000000\r\n"
      "v -1.000000 -1.000000 1.000000\r\n"
      "v -1.000000 -1.000000 -1.000000\r\n"
      "v 1.000000 1.000000 -0.999999\r\n"
      "v 0.999999 1.000000 1.000001\r\n"
      "v -1.000000 1.000000 1.000000\r\n"
      "v -1.000000 1.000000 -1.000000\r\n"
      "vt 0.0 0.0\r\nvt 1.0 0.0\r\nvt 1.0 1.0\r\nvt 0.0 1.0\r\n"
      "vn 0.0000 -1.0000 0.0000\r\nvn 0.0000 1.0000 0.0000\r\nvn 1.0000 0.0000 0.0000\r\n"
      "vn -0.0000 -0.0000 1.0000\r\nvn -1.0000 -0.0000 -0.0000\r\nvn 0.0000 0.0000 -1.0000\r\n"
      "usemtl Material\r\n"
      "s off\r\n"
      "f 1/1/1 2/2/1 3/3/1 4/4/1\r\n"
      "f 5/1/2 8/2/2 7/3/2 6/4/2\r\n"
      "g side\r\n"
      "f 1/1/3 5/2/3 6/3/3 2/4/3\r\n"
      "f 2/1/4 6/2/4 7/3/4 3/4/4\r\n"
      "f 3/1/5 7/2/5 8/3/5 4/4/5\r\n"
      "f 5/1/6 1/2/6 4/3/6 8/4/6\r\n";
  const Mesh mesh = clbvh::load_obj(write("cube.obj", text));
  ASSERT_EQ(mesh.vertices.size(), 8u);
  ASSERT_EQ(mesh.triangles.size(), 12u);
  EXPECT_EQ(mesh.vertices[5], glm::vec3(0.999999f, 1.0f, 1.000001f));
  EXPECT_EQ(mesh.triangles[0], glm::uvec3(0, 1, 2));
  EXPECT_EQ(mesh.triangles[1], glm::uvec3(0, 2, 3));
  EXPECT_EQ(mesh.triangles[11], glm::uvec3(4, 3, 7));
  EXPECT_NO_THROW(clbvh::validate(mesh));
}

TEST_F(ObjFile, ErrorNamesPathAndLine) {
  const std::string path = write("bad.obj", "v 0 0 0\nv 1 0 0\nf 1 2 3\n");
  try {
    clbvh::load_obj(path);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(path + ":3: ", 0), 0u) << e.what();
  }
}

TEST_F(ObjFile, EmptyFile) {
  const Mesh mesh = clbvh::load_obj(write("empty.obj", ""));
  EXPECT_TRUE(mesh.vertices.empty());
  EXPECT_TRUE(mesh.triangles.empty());
}

TEST_F(ObjFile, MissingFile) {
  const std::string path = (dir_ / "does_not_exist.obj").string();
  try {
    clbvh::load_obj(path);
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find("No such file or directory"), std::string::npos) << message;
  }
}

TEST_F(ObjFile, DirectoryIsUnreadable) {
  try {
    clbvh::load_obj(dir_.string());
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(dir_.string()), std::string::npos) << message;
    EXPECT_NE(message.find("Is a directory"), std::string::npos) << message;
  }
}

TEST_F(ObjFile, NoReadPermission) {
  if (::geteuid() == 0) GTEST_SKIP() << "root reads any file";
  const std::string path = write("secret.obj", "v 0 0 0\n");
  std::filesystem::permissions(path, std::filesystem::perms::none);
  try {
    clbvh::load_obj(path);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("Permission denied"), std::string::npos) << e.what();
  }
}

// A large enough text that the compressed stream spans several of load_obj's reads.
std::string grid_obj(int side) {
  std::string text = "# a grid\n";
  for (int y = 0; y <= side; ++y) {
    for (int x = 0; x <= side; ++x) {
      text += "v " + std::to_string(x) + " " + std::to_string(y) + " 0.25\n";
    }
  }
  for (int y = 0; y < side; ++y) {
    for (int x = 0; x < side; ++x) {
      const int a = y * (side + 1) + x + 1;
      text += "f " + std::to_string(a) + " " + std::to_string(a + 1) + " " +
              std::to_string(a + side + 2) + " " + std::to_string(a + side + 1) + "\n";
    }
  }
  return text;
}

TEST_F(ObjFile, GzipFileReadsAsItsText) {
  const std::string text = grid_obj(200);
  const Mesh plain = clbvh::load_obj(write("grid.obj", text));
  // Any name: the gzip header, not the extension, says how to read the file.
  for (const char* name : {"grid.obj.gz", "grid_compressed.obj"}) {
    const Mesh packed = clbvh::load_obj(write_gzip(name, text));
    ASSERT_EQ(packed.triangles.size(), 2u * 200 * 200) << name;
    EXPECT_EQ(packed.vertices, plain.vertices) << name;
    EXPECT_EQ(packed.triangles, plain.triangles) << name;
  }
}

TEST_F(ObjFile, GzipErrorNamesPathAndLineOfTheText) {
  const std::string path = write_gzip("bad.obj.gz", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n");
  try {
    clbvh::load_obj(path);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(path + ":4: ", 0), 0u) << e.what();
  }
}

TEST_F(ObjFile, TruncatedOrCorruptGzipIsAnError) {
  std::string packed;
  {
    const std::string path = write_gzip("whole.obj.gz", grid_obj(100));
    std::ifstream in(path, std::ios::binary);
    packed.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  ASSERT_GT(packed.size(), 1000u);
  std::string flipped = packed;
  flipped[packed.size() / 2] = static_cast<char>(flipped[packed.size() / 2] ^ 0x55);
  const struct Case {
    const char* name;
    std::string bytes;
  } cases[] = {
      {"cut.obj.gz", packed.substr(0, packed.size() / 2)},          // stream cut short
      {"cut_trailer.obj.gz", packed.substr(0, packed.size() - 4)},  // length missing
      {"flipped.obj.gz", flipped},                                  // bad data or checksum
      {"header_only.obj.gz", packed.substr(0, 10)},
  };
  for (const Case& c : cases) {
    const std::string path = write(c.name, c.bytes);
    try {
      const Mesh mesh = clbvh::load_obj(path);
      ADD_FAILURE() << c.name << ": no error, " << mesh.triangles.size() << " triangles";
    } catch (const Error& e) {
      const std::string message = e.what();
      const std::string start = "cannot read '" + path + "'";
      EXPECT_EQ(message.rfind(start, 0), 0u) << message;
    }
  }
}

#ifdef CLBVH_SHARED_SCENES_DIR
TEST(ObjScene, CornellBoxFromSharedScenes) {
  const std::filesystem::path path =
      std::filesystem::path(CLBVH_SHARED_SCENES_DIR) / "cornell_box.obj";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " is not there";
  const Mesh mesh = clbvh::load_obj(path.string());
  EXPECT_EQ(mesh.vertices.size(), 72u);
  EXPECT_EQ(mesh.triangles.size(), 36u);
}

TEST(ObjScene, BearFurFromItsGzipFile) {
  const std::filesystem::path path =
      std::filesystem::path(CLBVH_SHARED_SCENES_DIR) / "bear_fur.obj.gz";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " is not there";
  const Mesh mesh = clbvh::load_obj(path.string());  // counts from the scenes' MANIFEST.md
  EXPECT_EQ(mesh.vertices.size(), 608531u);
  EXPECT_EQ(mesh.triangles.size(), 923818u);
}
#endif

}  // namespace

// Rotation ops: the 6D column convention on hand cases, orthonormality, round trips,
// broadcasting products against plain loops, float64 gradient checks, shape errors.
#include <cmath>

#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "nn/ops/rotation.h"
#include "support/gradcheck.h"
#include "support/helpers.h"

using diva::test::error_of;

using namespace diva::nn;
using diva::test::rand64;
using diva::test::vec64;
using V = std::vector<Tensor>;

namespace {
double det3(const Tensor& R, int64_t n) {
  auto m = [&](int i, int j) { return R.get(n * 9 + i * 3 + j); };
  return m(0, 0) * (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1)) - m(0, 1) * (m(1, 0) * m(2, 2) - m(1, 2) * m(2, 0)) +
         m(0, 2) * (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0));
}
}  // namespace

TEST_CASE("rot6d_to_matrix: the 6D is the first two columns", "[rotation]") {
  CHECK(ops::rot6d_to_matrix(vec64({1, 0, 0, 0, 1, 0}, {6})).to_vector() ==
        std::vector<double>{1, 0, 0, 0, 1, 0, 0, 0, 1});
  // Unnormalised, non-orthogonal input: a1 = (2, 0, 0), a2 = (1, 3, 0) -> identity.
  CHECK(ops::rot6d_to_matrix(vec64({2, 0, 0, 1, 3, 0}, {6})).to_vector() ==
        std::vector<double>{1, 0, 0, 0, 1, 0, 0, 0, 1});
  // c0 = e_y, c1 = e_z, so c2 = e_y x e_z = e_x: R = [[0, 0, 1], [1, 0, 0], [0, 1, 0]].
  Tensor R = ops::rot6d_to_matrix(vec64({0, 2, 0, 0, 0, 5}, {1, 6}));
  CHECK(R.shape() == Shape({1, 3, 3}));
  CHECK(R.to_vector() == std::vector<double>{0, 0, 1, 1, 0, 0, 0, 1, 0});
  CHECK(ops::matrix_to_rot6d(R).to_vector() == std::vector<double>{0, 1, 0, 0, 0, 1});
  // Random inputs give proper rotations, and the 6D of a rotation round-trips exactly.
  Tensor x = rand64({4, 5, 6}, 1);
  Tensor Rr = ops::rot6d_to_matrix(x);
  Tensor I = ops::rotmat_mul(ops::rotmat_transpose(Rr), Rr);
  for (int64_t n = 0; n < 20; ++n) {
    CHECK(det3(Rr, n) == Approx(1.0).epsilon(1e-12));
    for (int i = 0; i < 9; ++i) REQUIRE(I.get(n * 9 + i) == Approx(i % 4 == 0 ? 1.0 : 0.0).margin(1e-12));
  }
  CHECK(diva::test::max_rel_diff(ops::rot6d_to_matrix(ops::matrix_to_rot6d(Rr)), Rr) < 1e-14);
  // Float32 agrees; a degenerate input stays finite.
  CHECK(diva::test::max_rel_diff(ops::rot6d_to_matrix(x.to(DType::F32)).to(DType::F64), Rr) < 1e-5);
  Tensor deg = ops::rot6d_to_matrix(vec64({0, 0, 0, 1, 1, 0}, {6}));
  for (int i = 0; i < 9; ++i) CHECK(std::isfinite(deg.get(i)));
}

TEST_CASE("rotmat_mul, rotmat_apply, rotmat_transpose: values and broadcasting", "[rotation]") {
  // Rz(90 deg) maps x to y; applying it twice maps x to -x.
  Tensor Rz = vec64({0, -1, 0, 1, 0, 0, 0, 0, 1}, {3, 3});
  CHECK(ops::rotmat_apply(Rz, vec64({1, 0, 0}, {3})).to_vector() == std::vector<double>{0, 1, 0});
  CHECK(ops::rotmat_apply(ops::rotmat_mul(Rz, Rz), vec64({1, 0, 0}, {3})).to_vector() ==
        std::vector<double>{-1, 0, 0});
  CHECK(ops::rotmat_transpose(Rz).to_vector() == std::vector<double>{0, 1, 0, -1, 0, 0, 0, 0, 1});
  // (2, 1, 3, 3) @ (4, 3, 3) -> (2, 4, 3, 3), against plain loops.
  Tensor a = rand64({2, 1, 3, 3}, 2), b = rand64({4, 3, 3}, 3);
  Tensor c = ops::rotmat_mul(a, b);
  REQUIRE(c.shape() == Shape({2, 4, 3, 3}));
  for (int p = 0; p < 2; ++p)
    for (int q = 0; q < 4; ++q)
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
          double s = 0, mag = 0;
          for (int k = 0; k < 3; ++k) {
            s += a.get(p * 9 + i * 3 + k) * b.get(q * 9 + k * 3 + j);
            mag += std::abs(a.get(p * 9 + i * 3 + k) * b.get(q * 9 + k * 3 + j));
          }
          // A 3-term dot product's rounding is bounded by its terms, not by the (possibly
          // cancelled) sum: a compiler may fuse a * b + c where the CPU has FMA (ARM64).
          REQUIRE(std::abs(c.get(((p * 4 + q) * 3 + i) * 3 + j) - s) <= 1e-15 * mag);
        }
  // Per-joint rotations (J, 3, 3) applied to a batch of points (B, J, 3).
  Tensor Rj = ops::rot6d_to_matrix(rand64({5, 6}, 4)), v = rand64({2, 5, 3}, 5);
  Tensor w = ops::rotmat_apply(Rj, v);
  REQUIRE(w.shape() == Shape({2, 5, 3}));
  for (int bb = 0; bb < 2; ++bb)
    for (int j = 0; j < 5; ++j)
      for (int i = 0; i < 3; ++i) {
        double s = 0, mag = 0;
        for (int k = 0; k < 3; ++k) {
          s += Rj.get(j * 9 + i * 3 + k) * v.get((bb * 5 + j) * 3 + k);
          mag += std::abs(Rj.get(j * 9 + i * 3 + k) * v.get((bb * 5 + j) * 3 + k));
        }
        REQUIRE(std::abs(w.get((bb * 5 + j) * 3 + i) - s) <= 1e-15 * mag);
      }
  // A large batch takes the threaded path and agrees with the per-matrix result.
  Tensor big = ops::rot6d_to_matrix(rand64({256, 29, 6}, 6));
  Tensor sq = ops::rotmat_mul(big, big);
  Tensor last = ops::rotmat_mul(ops::slice(big, 0, 255, 256), ops::slice(big, 0, 255, 256));
  for (int64_t i = 0; i < last.numel(); ++i) REQUIRE(sq.get(255 * 29 * 9 + i) == last.get(i));
}

TEST_CASE("gradcheck: rot6d_to_matrix and matrix_to_rot6d", "[rotation][grad]") {
  const Shape shapes[] = {{6}, {3, 6}, {2, 2, 6}};
  for (const Shape& s : shapes) {
    CHECK_GRAD("rot6d_to_matrix " + s.str(), [](const V& v) { return ops::rot6d_to_matrix(v[0]); },
               V{rand64(s, 7)});
  }
  // Nearly orthogonal, nearly unit input (the regime training sits in) and a large scale.
  Tensor near = vec64({1.0, 0.05, -0.02, 0.03, 0.98, 0.1}, {6}).set_requires_grad(true);
  CHECK_GRAD("rot6d_to_matrix near identity", [](const V& v) { return ops::rot6d_to_matrix(v[0]); }, V{near});
  CHECK_GRAD("rot6d_to_matrix scaled", [](const V& v) { return ops::rot6d_to_matrix(v[0]); },
             V{rand64({2, 6}, 8, 10.0)});
  CHECK_GRAD("matrix_to_rot6d", [](const V& v) { return ops::matrix_to_rot6d(v[0]); }, V{rand64({2, 3, 3}, 9)});
  CHECK_GRAD("6d round trip", [](const V& v) { return ops::matrix_to_rot6d(ops::rot6d_to_matrix(v[0])); },
             V{rand64({4, 6}, 10)});
}

TEST_CASE("gradcheck: rotmat_mul, rotmat_transpose, rotmat_apply with broadcasting", "[rotation][grad]") {
  struct Case {
    Shape a, b;
  };
  const Case mul_cases[] = {{{3, 3}, {3, 3}}, {{2, 3, 3}, {2, 3, 3}}, {{2, 1, 3, 3}, {4, 3, 3}},
                            {{3, 3}, {5, 3, 3}}, {{3, 2, 3, 3}, {3, 3}}};
  for (const Case& mc : mul_cases)
    CHECK_GRAD("rotmat_mul " + mc.a.str() + " @ " + mc.b.str(),
               [](const V& v) { return ops::rotmat_mul(v[0], v[1]); }, V{rand64(mc.a, 11), rand64(mc.b, 12)});
  CHECK_GRAD("rotmat_transpose", [](const V& v) { return ops::rotmat_transpose(v[0]); }, V{rand64({2, 4, 3, 3}, 13)});
  const Case apply_cases[] = {{{3, 3}, {3}}, {{5, 3, 3}, {2, 5, 3}}, {{2, 5, 3, 3}, {3}},
                              {{4, 3, 3}, {4, 3}}, {{2, 1, 3, 3}, {3, 3}}};
  for (const Case& ac : apply_cases)
    CHECK_GRAD("rotmat_apply " + ac.a.str() + " x " + ac.b.str(),
               [](const V& v) { return ops::rotmat_apply(v[0], v[1]); }, V{rand64(ac.a, 14), rand64(ac.b, 15)});
  // A chain like forward kinematics: 6D -> matrices -> parent-child composition -> offsets.
  CHECK_GRAD("fk chain", [](const V& v) {
    Tensor R = ops::rot6d_to_matrix(v[0]);  // (2, 3, 3, 3): batch 2, 3 joints
    Tensor parent = ops::slice(R, 1, 0, 1);
    Tensor child = ops::rotmat_mul(parent, ops::slice(R, 1, 1, 3));
    return ops::rotmat_apply(ops::rotmat_transpose(child), v[1]);
  }, V{rand64({2, 3, 6}, 16), rand64({2, 3}, 17)});
}

TEST_CASE("rotation: errors name the op and the shapes", "[rotation]") {
  std::string m = error_of([] { ops::rot6d_to_matrix(Tensor::zeros({2, 5}, DType::F64)); });
  CHECK(m.find("rot6d_to_matrix") != std::string::npos);
  CHECK(m.find("(2, 5)") != std::string::npos);
  m = error_of([] { ops::rotmat_mul(Tensor::zeros({2, 3, 3}, DType::F64), Tensor::zeros({4, 3, 3}, DType::F64)); });
  CHECK(m.find("rotmat_mul") != std::string::npos);
  CHECK(m.find("(2, 3, 3)") != std::string::npos);
  CHECK(m.find("(4, 3, 3)") != std::string::npos);
  CHECK_THROWS_AS(ops::rotmat_mul(Tensor::zeros({3, 4}, DType::F64), Tensor::zeros({3, 3}, DType::F64)), diva::Error);
  CHECK_THROWS_AS(ops::rotmat_mul(Tensor::zeros({3, 3}), Tensor::zeros({3, 3}, DType::F64)), diva::Error);
  CHECK_THROWS_AS(ops::rotmat_transpose(Tensor::zeros({3}, DType::F64)), diva::Error);
  CHECK_THROWS_AS(ops::matrix_to_rot6d(Tensor::zeros({2, 2, 3}, DType::F64)), diva::Error);
  m = error_of([] { ops::rotmat_apply(Tensor::zeros({2, 3, 3}, DType::F64), Tensor::zeros({2, 4}, DType::F64)); });
  CHECK(m.find("rotmat_apply") != std::string::npos);
  CHECK(m.find("(2, 4)") != std::string::npos);
  CHECK_THROWS_AS(ops::rotmat_apply(Tensor::zeros({2, 3, 3}, DType::F64), Tensor::zeros({3, 3}, DType::F64)),
                  diva::Error);
}

// Optimizer bookkeeping, schedules, clipping, and checkpoint round trips and error paths.
#include <catch2/catch.hpp>

#include <hdf5.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>

#include "nn/checkpoint.h"
#include "nn/nn.h"
#include "nn/transformer.h"
#include "support/helpers.h"

using diva::test::error_of;

using namespace diva;
using namespace diva::nn;

namespace {
std::string tmp(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / "diva_tests";
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}
struct Net : Module {
  std::shared_ptr<TransformerEncoderLayer> enc;
  std::shared_ptr<Conv1d> head;
  std::shared_ptr<BatchNorm1d> bn;
  Net(Rng& rng, int64_t dim = 8) : Module("Net") {
    enc = register_module("enc", std::make_shared<TransformerEncoderLayer>(EncoderLayerOptions{dim, 2, 16, 0.1, 1e-5, false}, rng));
    head = register_module("head", std::make_shared<Conv1d>(Conv1dOptions{dim, 3, 3, 1, true}, rng));
    bn = register_module("bn", std::make_shared<BatchNorm1d>(BatchNorm1dOptions{3}));
  }
  Tensor forward(const Tensor& x, Rng* rng) {
    return bn->forward(head->forward(ops::transpose(enc->forward(x, Tensor(), rng), 1, 2)));
  }
};
}  // namespace

TEST_CASE("schedules: constant, step, cosine with warm-up", "[optim]") {
  LrSchedule s;
  s.base_lr = 1.0;
  s.warmup_steps = 4;
  CHECK(s.at(0) == Approx(0.25));
  CHECK(s.at(3) == Approx(1.0));
  CHECK(s.at(100) == Approx(1.0));
  s.kind = LrSchedule::Kind::Step;
  s.step_size = 10;
  s.gamma = 0.5;
  CHECK(s.at(13) == Approx(1.0));  // decay counts from the end of warm-up
  CHECK(s.at(14) == Approx(0.5));
  CHECK(s.at(24) == Approx(0.25));
  s.kind = LrSchedule::Kind::Cosine;
  s.total_steps = 104;
  s.min_lr = 0.1;
  CHECK(s.at(4) == Approx(1.0));
  CHECK(s.at(54) == Approx(0.55));
  CHECK(s.at(104) == Approx(0.1));
  CHECK(s.at(500) == Approx(0.1));
  CHECK_THROWS_AS(LrSchedule::parse_kind("linear"), Error);
}

TEST_CASE("clip_grad_norm scales to the bound and reports the norm", "[optim]") {
  Tensor a = Tensor::zeros({2}), b = Tensor::zeros({1});
  a.set_requires_grad(true);
  b.set_requires_grad(true);
  a.set_grad(Tensor::from_vector(std::vector<float>{3, 0}, {2}));
  b.set_grad(Tensor::from_vector(std::vector<float>{4}, {1}));
  NamedTensors p{{"a", a}, {"b", b}};
  CHECK(clip_grad_norm(p, 10.0) == Approx(5.0));
  CHECK(a.grad().get(0) == Approx(3.0));
  CHECK(clip_grad_norm(p, 1.0) == Approx(5.0));
  CHECK(grad_norm(p) == Approx(1.0).epsilon(1e-5));
}

TEST_CASE("Adam: one step counter per step(), state keyed by name", "[optim]") {
  Rng rng(1);
  Net net(rng);
  Adam opt(net.named_parameters(), AdamOptions{});
  Tensor x = randn({2, 5, 8}, rng);
  for (int i = 0; i < 3; ++i) {
    opt.zero_grad();
    backward(ops::mean(ops::square(net.forward(x, &rng))));
    opt.step();
  }
  CHECK(opt.step_count() == 3);
  CHECK(opt.state().count("enc.self_attn.in_proj_weight") == 1);
  CHECK(opt.state().size() == net.named_parameters().size());
  CHECK_THROWS_AS(Adam(NamedTensors{{"a", Tensor::zeros({1})}, {"a", Tensor::zeros({1})}}, AdamOptions{}), Error);
}

TEST_CASE("checkpoint: save, load, bitwise-equal outputs and optimizer continuation", "[checkpoint]") {
  const std::string path = tmp("ckpt.h5");
  Rng rng(5);
  Net a(rng);
  Adam opt_a(a.named_parameters(), AdamOptions{});
  Tensor x = randn({3, 6, 8}, rng);
  Rng noise(9);
  for (int i = 0; i < 2; ++i) {
    opt_a.zero_grad();
    backward(ops::mean(ops::square(a.forward(x, &noise))));
    opt_a.step();
  }
  CheckpointInfo info;
  info.step = 2;
  info.has_rng = true;
  info.rng_state = noise.state();
  info.config = "[model]\nwidth = 8\n";
  save_checkpoint(path, a, &opt_a, info);
  CHECK(!std::filesystem::exists(path + ".tmp." + std::to_string(::getpid())));

  Rng other(123);
  Net b(other);
  Adam opt_b(b.named_parameters(), AdamOptions{});
  CheckpointInfo got = load_checkpoint(path, b, &opt_b);
  CHECK(got.step == 2);
  CHECK(got.config == info.config);
  CHECK(got.rng_state == info.rng_state);
  CHECK(opt_b.step_count() == 2);
  a.eval();
  b.eval();
  {
    NoGrad ng;
    CHECK(a.forward(x, nullptr).to_vector() == b.forward(x, nullptr).to_vector());
  }
  // One more identical training step on each gives bitwise-equal parameters.
  a.train();
  b.train();
  Rng na(31), nb(31);
  opt_a.zero_grad();
  backward(ops::mean(ops::square(a.forward(x, &na))));
  opt_a.step();
  opt_b.zero_grad();
  backward(ops::mean(ops::square(b.forward(x, &nb))));
  opt_b.step();
  auto pa = a.state(), pb = b.state();
  for (size_t i = 0; i < pa.size(); ++i) {
    INFO(pa[i].first);
    CHECK(pa[i].second.to_vector() == pb[i].second.to_vector());
  }
}

TEST_CASE("checkpoint: missing, unexpected and mis-shaped names in one message", "[checkpoint]") {
  const std::string path = tmp("ckpt_mismatch.h5");
  Rng rng(5);
  Net a(rng, 8);
  save_checkpoint(path, a, nullptr, CheckpointInfo{});
  Net wide(rng, 12);  // every encoder tensor mis-shaped
  const std::string m = error_of([&] { load_checkpoint(path, wide); });
  CHECK(m.find(path) != std::string::npos);
  CHECK(m.find("mis-shaped: enc.linear1.weight is (16, 8) in the file, the model has (16, 12)") != std::string::npos);
  struct Other : Module {
    Other(Rng& rng) : Module("Other") {
      register_module("head", std::make_shared<Conv1d>(Conv1dOptions{8, 3, 3, 1, true}, rng));
      register_module("extra", std::make_shared<Linear>(LinearOptions{2, 2, true}, rng));
    }
  } other(rng);
  const Tensor before = other.named_parameters().front().second.clone();
  const std::string m2 = error_of([&] { load_checkpoint(path, other); });
  CHECK(m2.find("missing: extra.weight (2, 2)") != std::string::npos);
  CHECK(m2.find("unexpected: enc.self_attn.in_proj_weight") != std::string::npos);
  CHECK(m2.find("unexpected: bn.running_mean") != std::string::npos);
  // All-or-nothing: the model is untouched.
  CHECK(other.named_parameters().front().second.to_vector() == before.to_vector());
  // Resuming needs optimizer state.
  Net b(rng, 8);
  Adam opt(b.named_parameters(), AdamOptions{});
  CHECK(error_of([&] { load_checkpoint(path, b, &opt); }).find("no optimizer state") != std::string::npos);
}

TEST_CASE("checkpoint: truncated and foreign files are clear errors", "[checkpoint]") {
  Rng rng(5);
  Net a(rng);
  const std::string path = tmp("ckpt_trunc.h5");
  save_checkpoint(path, a, nullptr, CheckpointInfo{});
  std::filesystem::resize_file(path, std::filesystem::file_size(path) * 2 / 3);
  CHECK(!error_of([&] { load_checkpoint(path, a); }).empty());
  const std::string foreign = tmp("foreign.h5");
  {
    h5::File f = h5::File::create(foreign);
    f.set_attr("/", "format", std::string("something-else"));
  }
  CHECK(error_of([&] { load_checkpoint(foreign, a); }).find("not a DivaTrack checkpoint") != std::string::npos);
  const std::string text = tmp("text.ckpt");
  std::ofstream(text) << "garbage";
  CHECK(error_of([&] { load_checkpoint(text, a); }).find("not an HDF5 file") != std::string::npos);
  {
    h5::File f = h5::File::create(foreign);
    f.set_attr("/", "format", std::string(kCheckpointFormat));
    f.set_attr("/", "format_version", int64_t(99));
  }
  CHECK(error_of([&] { load_checkpoint(foreign, a); }).find("version 99") != std::string::npos);
}

// Issue 18: a NaN weight loaded silently (divaeval then reported 19.7 % contact accuracy
// instead of 60.9 %, divatrack fell back on every frame). Every value is checked finite
// on load; the error names the first bad dataset, and the model is left untouched.
TEST_CASE("checkpoint: a NaN or Inf weight, buffer or moment is refused, naming the dataset", "[checkpoint]") {
  Rng rng(5);
  Net a(rng);
  const std::string path = tmp("ckpt_nan.h5");
  Rng rb(6);
  Net b(rb);
  const std::vector<float> before(b.head->weight.data<float>(), b.head->weight.data<float>() + b.head->weight.numel());
  a.head->weight.data<float>()[4] = std::nanf("");
  save_checkpoint(path, a, nullptr, CheckpointInfo{});
  std::string e = error_of([&] { load_checkpoint(path, b); });
  CHECK(e.find("model/head/weight") != std::string::npos);
  CHECK(e.find("NaN or Inf at element 4") != std::string::npos);
  CHECK(std::equal(before.begin(), before.end(), b.head->weight.data<float>()));
  a.head->weight.data<float>()[4] = 0.5f;
  a.bn->running_var.data<float>()[1] = INFINITY;
  save_checkpoint(path, a, nullptr, CheckpointInfo{});
  e = error_of([&] { load_checkpoint(path, b); });
  CHECK(e.find("model/bn/running_var") != std::string::npos);
  a.bn->running_var.data<float>()[1] = 1.f;
  // The optimizer's moments, read on resume.
  Adam adam(a.named_parameters(), {});
  for (auto& np : a.named_parameters()) np.second.set_grad(Tensor::full(np.second.shape(), 1e30, np.second.dtype()));  // v overflows to inf
  adam.step();
  save_checkpoint(path, a, &adam, CheckpointInfo{});
  Adam adam_b(b.named_parameters(), {});
  e = error_of([&] { load_checkpoint(path, b, &adam_b); });
  CHECK(e.find("optim/") != std::string::npos);
  CHECK(e.find("NaN or Inf") != std::string::npos);
}

// Issue 18: a checkpoint with a hard link from /model/loop back to /model made
// h5::File::datasets() walk forever (divatrack, divaeval and --resume all hung).
TEST_CASE("checkpoint: a hard-link cycle or a shared dataset is an error, not a hang", "[checkpoint]") {
  Rng rng(5);
  Net a(rng);
  const std::string path = tmp("ckpt_cycle.h5");
  for (const char* link : {"/model/loop", "/model/enc/loop", "/model/head/again"}) {
    save_checkpoint(path, a, nullptr, CheckpointInfo{});
    {
      const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
      REQUIRE(f >= 0);
      const char* target = std::string(link) == "/model/head/again" ? "/model/head/weight" : "/model";
      REQUIRE(H5Lcreate_hard(f, target, f, link, H5P_DEFAULT, H5P_DEFAULT) >= 0);
      H5Fclose(f);
    }
    const std::string e = error_of([&] { load_checkpoint(path, a); });
    INFO(e);
    CHECK(e.find(link) != std::string::npos);
    CHECK(e.find("links to the object already reached") != std::string::npos);
  }
}

// Version 1 was written in the HDF5 1.6 format, whose metadata has no checksums: such a
// file is refused before libhdf5 opens it (a damaged one made libhdf5 read past a heap
// buffer, fuzz/known/overflow-attribute-message.h5), in a message that says how to keep a
// trusted one. Rewritten in the 1.8 format (`h5repack -L`, as the message says), it loads
// with the same checks and saves as version 2 with the same values.
TEST_CASE("checkpoint: version-1 files are refused before libhdf5 opens them, and load once rewritten", "[checkpoint]") {
  const std::string v1 = std::string(DIVA_SOURCE_DIR) + "/fuzz/corpus/checkpoint/v1_linear_adam.h5";  // the v1 writer's
  auto linear = [] {
    Rng rng(9);
    LinearOptions lo;
    lo.in = 3, lo.out = 2;
    return Linear(lo, rng);
  };
  Linear lin = linear();
  const Linear untouched = linear();
  for (const std::string& e : {error_of([&] { h5::File::open(v1); }), error_of([&] { load_checkpoint(v1, lin); })}) {
    INFO(e);
    CHECK(e.find(v1) != std::string::npos);
    CHECK(e.find("superblock version 0") != std::string::npos);
    CHECK(e.find("no checksums") != std::string::npos);
    CHECK(e.find("h5repack -L") != std::string::npos);
  }
  CHECK(std::equal(lin.weight.data<float>(), lin.weight.data<float>() + 6, untouched.weight.data<float>()));
  {  // the same bytes as an in-memory image (the embedded-weights path): the same refusal
    std::ifstream in(v1, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string e = error_of([&] { h5::File::open_image(bytes.data(), bytes.size(), "image.h5"); });
    CHECK(e.find("image.h5: HDF5 superblock version 0") != std::string::npos);
  }
  // The fixture reader still takes h5py's default format (tests only).
  CHECK(h5::File::open_fixture(v1).superblock_version() == 0);
#ifdef DIVA_H5REPACK
  const std::string repacked = tmp("v1_repacked.h5");
  std::filesystem::remove(repacked);
  REQUIRE(std::system((std::string(DIVA_H5REPACK) + " -L '" + v1 + "' '" + repacked + "'").c_str()) == 0);
  Adam adam(lin.named_parameters(), {});
  {
    h5::File f = h5::File::open(repacked);
    CHECK(f.superblock_version() >= 2);
    CHECK(check_checkpoint_format(f) == 1);
  }
  const CheckpointInfo info = load_checkpoint(repacked, lin, &adam);
  CHECK(info.step == 3);
  CHECK(info.has_rng);
  CHECK(adam.step_count() == 0);
  CHECK(!std::equal(lin.weight.data<float>(), lin.weight.data<float>() + 6, untouched.weight.data<float>()));
  const std::string v2 = tmp("v1_resaved.h5");
  save_checkpoint(v2, lin, &adam, info);
  {
    h5::File f = h5::File::open(v2);
    CHECK(f.superblock_version() == 2);
    CHECK(check_checkpoint_format(f) == 2);
  }
  Linear back = linear();
  load_checkpoint(v2, back);
  CHECK(std::equal(lin.weight.data<float>(), lin.weight.data<float>() + 6, back.weight.data<float>()));
#else
  WARN("h5repack not found when configured (scripts/deps.sh installs hdf5-tools): the rewrite path is not tested");
#endif
}

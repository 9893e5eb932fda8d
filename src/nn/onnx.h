#pragma once
// ONNX models written by us: a graph builder and the protobuf wire format of onnx.proto
// (ModelProto, GraphProto, NodeProto, TensorProto, ValueInfoProto, AttributeProto), with
// no protobuf or onnx library behind it. docs/ARCHITECTURE.md says why (a measured
// choice against Debian's libonnx-dev); src/nn/onnx_layers.h emits our modules into a
// Graph and src/model/onnx_export.h the DivaTrack networks.
//
// What is written: ai.onnx opset kOpset (LayerNormalization is an opset-17 op), IR version
// kIrVersion (ONNX 1.12's, the one opset 17 came with), float32 tensors, initializers as
// little-endian raw_data. Repeated scalar attributes are written unpacked (onnx.proto is
// proto2, whose default that is; readers accept both).
#include <cstdint>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "nn/tensor.h"

namespace diva::nn::onnx {

constexpr int64_t kOpset = 17;
constexpr int64_t kIrVersion = 8;

// The protobuf wire format (developers.google.com/protocol-buffers/docs/encoding): a
// message is a sequence of (field number << 3 | wire type, value) records.
class ProtoWriter {
 public:
  void varint(uint64_t v);                                  // base-128, low group first
  void int_field(int field, int64_t v);                     // wire type 0 (negative: 10 bytes)
  void float_field(int field, float v);                     // wire type 5, little-endian
  void bytes_field(int field, const std::string& bytes);    // wire type 2: length, bytes
  void bytes_field(int field, const void* data, size_t n);
  void message_field(int field, const ProtoWriter& m) { bytes_field(field, m.bytes()); }
  const std::string& bytes() const { return buf_; }

 private:
  std::string buf_;
};

// A dimension of a graph input or output: a fixed size, or a symbol ("batch") that the
// runtime binds per call.
struct Dim {
  Dim(int64_t n) : size(n) {}  // NOLINT: {1, 29, 81} reads as shapes
  Dim(const char* s) : symbol(s) {}  // NOLINT
  int64_t size = -1;
  std::string symbol;
};

// A node attribute: an int, a float or a list of ints (all this project's graphs need).
struct Attr {
  enum Kind { Int, Float, Ints };
  static Attr i(std::string name, int64_t v) { return {std::move(name), Int, v, 0.f, {}}; }
  static Attr f(std::string name, float v) { return {std::move(name), Float, 0, v, {}}; }
  static Attr ints(std::string name, std::vector<int64_t> v) { return {std::move(name), Ints, 0, 0.f, std::move(v)}; }
  std::string name;
  Kind kind;
  int64_t i_value;
  float f_value;
  std::vector<int64_t> ints_value;
};

struct ModelInfo {
  std::string producer = "DivaTrack-cpp", producer_version, doc;
  int64_t model_version = 1;
  std::vector<std::pair<std::string, std::string>> metadata;  // metadata_props
};

// A graph under construction. Values are named; every node input must be a value defined
// before (an input, an initializer or an earlier node's output), so a wrong wiring fails
// here, naming the node, instead of in a runtime's loader. Node and output names are
// "<scope>/<Op>_<k>", the scope being the dotted module path that emitted them.
class Graph {
 public:
  explicit Graph(std::string name) : name_(std::move(name)) {}

  // A float32 graph input / output.
  std::string input(const std::string& name, const std::vector<Dim>& dims, const std::string& doc = "");
  void output(const std::string& value, const std::string& name, const std::vector<Dim>& dims,
              const std::string& doc = "");
  // Initializers. Float tensors are stored as float32 (an f64 tensor is rounded); the
  // name must be new. ints(): a 1-D int64 constant (shapes, Slice bounds), named and
  // shared by value.
  std::string weight(const std::string& name, const std::vector<int64_t>& dims, const std::vector<float>& values);
  std::string weight(const std::string& name, const Tensor& t);
  std::string ints(const std::vector<int64_t>& values);
  // One node; returns its (first) output. node_n: n outputs.
  std::string node(const std::string& op, const std::vector<std::string>& inputs, const std::vector<Attr>& attrs = {});
  std::vector<std::string> node_n(const std::string& op, const std::vector<std::string>& inputs, int n,
                                  const std::vector<Attr>& attrs = {});

  // Scope for node names while it lives: Graph::Scope s(g, "proj.uc.encoder").
  class Scope {
   public:
    Scope(Graph& g, const std::string& name) : g_(g) { g_.scopes_.push_back(name); }
    ~Scope() { g_.scopes_.pop_back(); }
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;

   private:
    Graph& g_;
  };

  bool has(const std::string& value) const { return defined_.count(value) > 0; }
  int64_t num_nodes() const { return int64_t(nodes_.size()); }
  int64_t num_weights() const { return weight_count_; }  // float values in initializers
  // The ModelProto, serialised.
  std::string serialize(const ModelInfo& info) const;

 private:
  struct Node {
    std::string op, name;
    std::vector<std::string> inputs, outputs;
    std::vector<Attr> attrs;
  };
  struct ValueInfo {
    std::string name, doc;
    std::vector<Dim> dims;
  };
  std::string fresh(const std::string& op);
  void define(const std::string& value, const char* what);
  void require(const std::string& value, const std::string& node) const;
  std::string name_;
  std::vector<Node> nodes_;
  std::vector<ValueInfo> inputs_, outputs_;
  std::vector<ProtoWriter> initializers_;  // each a serialised TensorProto
  std::set<std::string> defined_;
  std::vector<std::pair<std::vector<int64_t>, std::string>> ints_;
  std::vector<std::string> scopes_;
  int64_t counter_ = 0, weight_count_ = 0;
};

}  // namespace diva::nn::onnx

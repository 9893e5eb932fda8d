#include "nn/onnx.h"

#include <cstring>

#include "nn/error.h"

namespace diva::nn::onnx {

namespace {
// Wire types and the onnx.proto field numbers we write.
constexpr int kVarint = 0, kLengthDelimited = 2, kFixed32 = 5;
constexpr int kFloat = 1, kInt64 = 7;  // TensorProto.DataType
constexpr int kAttrFloat = 1, kAttrInt = 2, kAttrInts = 7;  // AttributeProto.AttributeType

ProtoWriter value_info(const std::string& name, const std::vector<Dim>& dims, const std::string& doc) {
  ProtoWriter shape;
  for (const Dim& d : dims) {
    ProtoWriter dim;
    if (d.symbol.empty())
      dim.int_field(1, d.size);  // dim_value
    else
      dim.bytes_field(2, d.symbol);  // dim_param
    shape.message_field(1, dim);
  }
  ProtoWriter tensor;
  tensor.int_field(1, kFloat);  // elem_type
  tensor.message_field(2, shape);
  ProtoWriter type;
  type.message_field(1, tensor);  // tensor_type
  ProtoWriter v;
  v.bytes_field(1, name);
  v.message_field(2, type);
  if (!doc.empty()) v.bytes_field(3, doc);
  return v;
}

ProtoWriter attribute(const Attr& a) {
  ProtoWriter w;
  w.bytes_field(1, a.name);
  switch (a.kind) {
    case Attr::Int:
      w.int_field(3, a.i_value);
      w.int_field(20, kAttrInt);
      break;
    case Attr::Float:
      w.float_field(2, a.f_value);
      w.int_field(20, kAttrFloat);
      break;
    case Attr::Ints:
      for (int64_t v : a.ints_value) w.int_field(8, v);
      w.int_field(20, kAttrInts);
      break;
  }
  return w;
}

std::string join(const std::vector<std::string>& parts) {
  std::string s;
  for (const std::string& p : parts) s += (s.empty() ? "" : ".") + p;
  return s;
}
}  // namespace

void ProtoWriter::varint(uint64_t v) {
  while (v >= 0x80) {
    buf_ += char((v & 0x7f) | 0x80);
    v >>= 7;
  }
  buf_ += char(v);
}

void ProtoWriter::int_field(int field, int64_t v) {
  varint(uint64_t(field) << 3 | kVarint);
  varint(uint64_t(v));  // two's complement: a negative int64 takes ten bytes, as protobuf's
}

void ProtoWriter::float_field(int field, float v) {
  varint(uint64_t(field) << 3 | kFixed32);
  uint32_t u;
  std::memcpy(&u, &v, 4);
  for (int k = 0; k < 4; ++k) buf_ += char((u >> (8 * k)) & 0xff);
}

void ProtoWriter::bytes_field(int field, const void* data, size_t n) {
  varint(uint64_t(field) << 3 | kLengthDelimited);
  varint(n);
  buf_.append(static_cast<const char*>(data), n);
}

void ProtoWriter::bytes_field(int field, const std::string& bytes) { bytes_field(field, bytes.data(), bytes.size()); }

void Graph::define(const std::string& value, const char* what) {
  DIVA_CHECK(!value.empty(), "onnx graph '", name_, "': empty ", what, " name");
  DIVA_CHECK(defined_.insert(value).second, "onnx graph '", name_, "': ", what, " '", value,
             "' is already defined");
}

void Graph::require(const std::string& value, const std::string& node) const {
  DIVA_CHECK(defined_.count(value), "onnx graph '", name_, "': node ", node, " reads '", value,
             "', which nothing defines before it");
}

std::string Graph::fresh(const std::string& op) {
  const std::string scope = join(scopes_);
  return (scope.empty() ? "" : scope + "/") + op + "_" + std::to_string(counter_++);
}

std::string Graph::input(const std::string& name, const std::vector<Dim>& dims, const std::string& doc) {
  define(name, "input");
  inputs_.push_back({name, doc, dims});
  return name;
}

void Graph::output(const std::string& value, const std::string& name, const std::vector<Dim>& dims,
                   const std::string& doc) {
  require(value, "output " + name);
  // A graph output is a value name: give the value its public name with an Identity.
  define(name, "output");
  nodes_.push_back({"Identity", fresh("Identity"), {value}, {name}, {}});
  outputs_.push_back({name, doc, dims});
}

std::string Graph::weight(const std::string& name, const std::vector<int64_t>& dims, const std::vector<float>& values) {
  int64_t n = 1;
  for (int64_t d : dims) n *= d;
  DIVA_CHECK(n == int64_t(values.size()), "onnx weight '", name, "': ", values.size(), " values for ", n,
             " elements");
  define(name, "initializer");
  ProtoWriter t;
  for (int64_t d : dims) t.int_field(1, d);
  t.int_field(2, kFloat);
  t.bytes_field(8, name);
  // raw_data is little-endian float32: copy bytes in that order whatever the host's.
  std::string raw(values.size() * 4, '\0');
  for (size_t i = 0; i < values.size(); ++i) {
    uint32_t u;
    std::memcpy(&u, &values[i], 4);
    for (int k = 0; k < 4; ++k) raw[i * 4 + size_t(k)] = char((u >> (8 * k)) & 0xff);
  }
  t.bytes_field(9, raw);
  initializers_.push_back(std::move(t));
  weight_count_ += n;
  return name;
}

std::string Graph::weight(const std::string& name, const Tensor& t) {
  std::vector<int64_t> dims;
  for (int i = 0; i < t.dim(); ++i) dims.push_back(t.size(i));
  std::vector<float> v(size_t(t.numel()));
  for (int64_t i = 0; i < t.numel(); ++i) v[size_t(i)] = float(t.get(i));
  return weight(name, dims, v);
}

std::string Graph::ints(const std::vector<int64_t>& values) {
  for (const auto& [v, name] : ints_)
    if (v == values) return name;
  std::string name = "const_i64";
  for (int64_t x : values) name += "_" + (x < 0 ? "m" + std::to_string(-x) : std::to_string(x));
  define(name, "initializer");
  ProtoWriter t;
  t.int_field(1, int64_t(values.size()));
  t.int_field(2, kInt64);
  t.bytes_field(8, name);
  std::string raw(values.size() * 8, '\0');
  for (size_t i = 0; i < values.size(); ++i)
    for (int k = 0; k < 8; ++k) raw[i * 8 + size_t(k)] = char((uint64_t(values[i]) >> (8 * k)) & 0xff);
  t.bytes_field(9, raw);
  initializers_.push_back(std::move(t));
  ints_.emplace_back(values, name);
  return name;
}

std::vector<std::string> Graph::node_n(const std::string& op, const std::vector<std::string>& inputs, int n,
                                       const std::vector<Attr>& attrs) {
  DIVA_CHECK(n >= 1, "onnx node ", op, ": at least one output");
  const std::string name = fresh(op);
  for (const std::string& in : inputs) require(in, name);
  std::vector<std::string> outs;
  for (int k = 0; k < n; ++k) {
    outs.push_back(n == 1 ? name : name + ":" + std::to_string(k));
    define(outs.back(), "node output");
  }
  nodes_.push_back({op, name, inputs, outs, attrs});
  return outs;
}

std::string Graph::node(const std::string& op, const std::vector<std::string>& inputs, const std::vector<Attr>& attrs) {
  return node_n(op, inputs, 1, attrs)[0];
}

std::string Graph::serialize(const ModelInfo& info) const {
  ProtoWriter g;
  for (const Node& n : nodes_) {
    ProtoWriter w;
    for (const std::string& in : n.inputs) w.bytes_field(1, in);
    for (const std::string& out : n.outputs) w.bytes_field(2, out);
    w.bytes_field(3, n.name);
    w.bytes_field(4, n.op);
    for (const Attr& a : n.attrs) w.message_field(5, attribute(a));
    g.message_field(1, w);
  }
  g.bytes_field(2, name_);
  for (const ProtoWriter& t : initializers_) g.message_field(5, t);
  for (const ValueInfo& v : inputs_) g.message_field(11, value_info(v.name, v.dims, v.doc));
  for (const ValueInfo& v : outputs_) g.message_field(12, value_info(v.name, v.dims, v.doc));

  ProtoWriter m;
  m.int_field(1, kIrVersion);
  m.bytes_field(2, info.producer);
  if (!info.producer_version.empty()) m.bytes_field(3, info.producer_version);
  m.int_field(5, info.model_version);
  if (!info.doc.empty()) m.bytes_field(6, info.doc);
  m.message_field(7, g);
  ProtoWriter opset;
  opset.bytes_field(1, std::string());  // the default domain, ai.onnx
  opset.int_field(2, kOpset);
  m.message_field(8, opset);
  for (const auto& [k, v] : info.metadata) {
    ProtoWriter e;
    e.bytes_field(1, k);
    e.bytes_field(2, v);
    m.message_field(14, e);
  }
  return m.bytes();
}

}  // namespace diva::nn::onnx

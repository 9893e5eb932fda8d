#pragma once
// A small RAII layer over the HDF5 C API, the one way this project reads and writes HDF5
// (checkpoints, clips, fixtures). Every failure throws diva::Error naming the file, the
// object and what was expected; HDF5's own error printing is switched off.
//
// Names are slash paths ("fmodel/proj/uc/weight"); writing creates intermediate groups.
// The HDF5 library in Debian is not built thread-safe: use a File from one thread.
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "nn/tensor.h"

namespace diva::h5 {

using Dims = std::vector<int64_t>;

class File {
 public:
  // Creates (truncating) a file for writing.
  static File create(const std::string& path);
  // Opens an existing file; a missing, truncated or non-HDF5 file is a clear error.
  static File open(const std::string& path, bool writable = false);
  // Opens, read-only, an HDF5 file held in memory (a checkpoint compiled into a binary,
  // say) through HDF5's core driver; the image is copied, so `data` may go away after the
  // call. `name` stands for the path in messages. A buffer that is not an HDF5 file is a
  // clear error.
  static File open_image(const void* data, size_t size, const std::string& name);
  File(File&&) noexcept;
  File& operator=(File&&) noexcept;
  ~File();
  void close();  // flushes; further use throws

  const std::string& path() const { return path_; }
  bool exists(const std::string& name) const;
  void create_group(const std::string& name);  // with intermediate groups; existing is fine  // any link along the path missing -> false
  bool is_dataset(const std::string& name) const;
  std::vector<std::string> children(const std::string& group = "/") const;
  // Every dataset below `group`, as paths relative to it, sorted.
  std::vector<std::string> datasets(const std::string& group = "/") const;

  // Datasets of float, double, int32, int64, uint8. dims = outermost first.
  void write(const std::string& name, const float* data, const Dims& dims);
  void write(const std::string& name, const double* data, const Dims& dims);
  void write(const std::string& name, const int32_t* data, const Dims& dims);
  void write(const std::string& name, const int64_t* data, const Dims& dims);
  void write(const std::string& name, const uint8_t* data, const Dims& dims);
  void write_tensor(const std::string& name, const nn::Tensor& t);
  void write_strings(const std::string& name, const std::vector<std::string>& values);

  Dims dims(const std::string& name) const;
  // Reads a numeric dataset converted to T. When `expect` is given, its rank and every
  // extent >= 0 must match (-1 = any); a mismatch names the dataset and both shapes.
  template <class T>
  std::vector<T> read(const std::string& name, const Dims& expect = {}, Dims* got = nullptr) const;
  // Reads into a tensor of the given dtype (shape from the file, checked against expect).
  nn::Tensor read_tensor(const std::string& name, nn::DType dtype, const Dims& expect = {}) const;
  std::vector<std::string> read_strings(const std::string& name) const;

  // Attributes on an object (group or dataset; "/" is the file).
  void set_attr(const std::string& obj, const std::string& key, const std::string& value);
  void set_attr(const std::string& obj, const std::string& key, double value);
  void set_attr(const std::string& obj, const std::string& key, int64_t value);
  void set_attr(const std::string& obj, const std::string& key, const std::vector<int64_t>& v);
  bool has_attr(const std::string& obj, const std::string& key) const;
  std::string attr_string(const std::string& obj, const std::string& key) const;
  double attr_double(const std::string& obj, const std::string& key) const;
  int64_t attr_int(const std::string& obj, const std::string& key) const;
  std::vector<int64_t> attr_ints(const std::string& obj, const std::string& key) const;

 private:
  File(int64_t id, std::string path) : id_(id), path_(std::move(path)) {}
  int64_t id_ = -1;
  std::string path_;
};

// Writes through `write` into `path + ".tmp.<pid>"`, then renames over `path`, so a crash never
// leaves a torn file at `path`. On error the temporary is removed and the old file stays.
void write_atomically(const std::string& path, const std::function<void(File&)>& write);

}  // namespace diva::h5

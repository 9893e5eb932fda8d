#pragma once
// A small RAII layer over the HDF5 C API, the one way this project reads and writes HDF5
// (checkpoints, clips, fixtures). Every failure throws diva::Error naming the file, the
// object and what was expected; HDF5's own error printing is switched off.
//
// Names are slash paths ("fmodel/proj/uc/weight"); writing creates intermediate groups.
// The HDF5 library in Debian is not built thread-safe: use a File from one thread.
//
// Files from strangers (docs/FORMAT.md, "Reading files from strangers"). A model or clip
// may come from anyone, so reading checks everything it can before libhdf5 touches the
// part of the file concerned, and bounds everything it allocates:
// - before opening: the HDF5 signature at byte 0, superblock version 2 or 3 (metadata
//   with checksums; the 1.6 format's unchecked headers are refused), 8-byte offsets and
//   lengths;
// - links: every name is resolved one hard link at a time (soft and external links are
//   refused), and a walk over a group (datasets()) visits each object once, so a link
//   cycle is an error instead of a hang;
// - datasets: before H5Dread, the stored type (a standard IEEE float or integer for
//   numbers, a fixed-length string for strings; variable-length data, whose reads go
//   through libhdf5's global heap, is refused), the rank and every extent against the
//   caller's schema, and the storage: contiguous or compact, no filters, no external
//   files, exactly elements x element size bytes, inside the file. So nothing is
//   allocated that the file does not hold;
// - floats read are all finite (the first NaN or Inf names the dataset and element);
// - attributes: one element for a scalar (an array in its place would overflow the read),
//   fixed-length strings of bounded size, bounded integer arrays.
// open_fixture() relaxes the storage rules (chunked, deflated datasets) for the test
// fixtures h5py writes for this project (tools/); never use it for a user's file.
//
// Writing: superblock version 2 and version-2 object headers (HDF5 1.8 format), whose
// metadata carries checksums that libhdf5 verifies on read, so a damaged file fails
// cleanly; links and attributes stay in the (checksummed) object headers.
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "nn/tensor.h"

namespace diva::h5 {

using Dims = std::vector<int64_t>;

// Limits of what a reader takes from a file (an error beyond them, never an allocation).
constexpr size_t kMaxStringBytes = size_t(1) << 20;  // one string attribute or element
constexpr int64_t kMaxObjects = int64_t(1) << 16;    // objects one datasets() walk visits
constexpr int kMaxDepth = 32;                        // groups nested below the walked one

class File {
 public:
  // Creates (truncating) a file for writing.
  static File create(const std::string& path);
  // Opens an existing file read-only; a missing, truncated or non-HDF5 file is a clear
  // error, and so is one in the HDF5 1.6 format (superblock 0 or 1, no checksums).
  static File open(const std::string& path);
  // Opens, read-only, an HDF5 file held in memory (a checkpoint compiled into a binary,
  // say) through HDF5's core driver; the image is copied, so `data` may go away after the
  // call. `name` stands for the path in messages. A buffer that is not an HDF5 file is a
  // clear error.
  static File open_image(const void* data, size_t size, const std::string& name);
  // A fixture of this project's tests, written by h5py (tools/): as open(), but the 1.6
  // format (h5py's default) and chunked, deflate/shuffle-filtered datasets are read too.
  // Not for files from users.
  static File open_fixture(const std::string& path);
  File(File&&) noexcept;
  File& operator=(File&&) noexcept;
  ~File();
  void close();  // flushes; further use throws

  const std::string& path() const { return path_; }
  uint64_t size() const { return size_; }  // bytes of the file (or image) when opened
  // The superblock version read before opening: 0 or 1 (HDF5 1.6 format, no metadata
  // checksums), 2 or 3 (1.8 format and later, checksummed). -1 for a file being written.
  int superblock_version() const { return superblock_; }

  // Any link along the path missing -> false. A soft or external link on the way throws.
  bool exists(const std::string& name) const;
  void create_group(const std::string& name);  // with intermediate groups; existing is fine
  bool is_dataset(const std::string& name) const;
  // The links of a group, in name order (each checked to be a hard link).
  std::vector<std::string> children(const std::string& group = "/") const;
  // Every dataset below `group`, as paths relative to it, sorted. Each object is visited
  // once: an object reached a second time (a hard-link cycle, or two links to one dataset)
  // is an error naming both paths; so is anything but groups and datasets.
  std::vector<std::string> datasets(const std::string& group = "/") const;

  // Datasets of float, double, int32, int64, uint8. dims = outermost first.
  void write(const std::string& name, const float* data, const Dims& dims);
  void write(const std::string& name, const double* data, const Dims& dims);
  void write(const std::string& name, const int32_t* data, const Dims& dims);
  void write(const std::string& name, const int64_t* data, const Dims& dims);
  void write(const std::string& name, const uint8_t* data, const Dims& dims);
  void write_tensor(const std::string& name, const nn::Tensor& t);
  // A 1-D dataset of fixed-length UTF-8 strings (the longest one's bytes, NUL-padded).
  void write_strings(const std::string& name, const std::vector<std::string>& values);

  Dims dims(const std::string& name) const;
  // Reads a numeric dataset converted to T (a float dataset for float / double, an integer
  // one for the integer types). When `expect` is given, its rank and every extent >= 0
  // must match (-1 = any); a mismatch names the dataset and both shapes. Floats must all
  // be finite. Every check above is made before any data is read.
  template <class T>
  std::vector<T> read(const std::string& name, const Dims& expect = {}, Dims* got = nullptr) const;
  // Reads into a tensor of the given dtype (shape from the file, checked against expect).
  nn::Tensor read_tensor(const std::string& name, nn::DType dtype, const Dims& expect = {}) const;
  // A 1-D dataset of at most `max_count` fixed-length strings (trailing NULs dropped).
  std::vector<std::string> read_strings(const std::string& name, int64_t max_count) const;

  // Attributes on an object (group or dataset; "/" is the file).
  void set_attr(const std::string& obj, const std::string& key, const std::string& value);
  void set_attr(const std::string& obj, const std::string& key, double value);
  void set_attr(const std::string& obj, const std::string& key, int64_t value);
  void set_attr(const std::string& obj, const std::string& key, const std::vector<int64_t>& v);
  bool has_attr(const std::string& obj, const std::string& key) const;
  std::string attr_string(const std::string& obj, const std::string& key) const;
  double attr_double(const std::string& obj, const std::string& key) const;
  int64_t attr_int(const std::string& obj, const std::string& key) const;
  std::vector<int64_t> attr_ints(const std::string& obj, const std::string& key, int64_t max_count = 1024) const;

 private:
  enum class Mode { Write, Strict, Fixture };
  File(int64_t id, std::string path, Mode mode, uint64_t size, int superblock)
      : id_(id), path_(std::move(path)), mode_(mode), size_(size), superblock_(superblock) {}
  static File open_file(const std::string& path, Mode mode);
  int64_t open_dataset(const std::string& name, int kind, const Dims& expect, Dims& got, size_t& elem) const;
  int64_t id_ = -1;
  std::string path_;
  Mode mode_ = Mode::Strict;
  uint64_t size_ = 0;
  int superblock_ = -1;
};

// Writes through `write` into `path + ".tmp.<pid>"`, then renames over `path`, so a crash never
// leaves a torn file at `path`. On error the temporary is removed and the old file stays.
void write_atomically(const std::string& path, const std::function<void(File&)>& write);

// Removes the temporaries "<path>.tmp.<pid>" that a process which no longer runs left
// when it died while writing `path` (write_atomically() and the manifest writer); this
// process's own and those of live processes stay. A run calls it for its outputs when it
// starts, and write_atomically() before each write. Returns the files removed.
std::vector<std::string> remove_stale_temporaries(const std::string& path);

}  // namespace diva::h5

#pragma once
// Whole files written at once (ONNX models, HTML reports): through `path + ".tmp.<pid>"`,
// flushed, then renamed over `path`, so a failure never leaves a torn file there and the
// old file stays (HDF5 files have h5::write_atomically).
#include <string>

namespace diva::nn {

void write_file_atomically(const std::string& path, const std::string& bytes);

}  // namespace diva::nn

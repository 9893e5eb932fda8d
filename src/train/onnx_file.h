#pragma once
// `divatrain export`: an F-Model checkpoint as an ONNX file (model/onnx_export.h), with the
// checkpoint's config, step and feature options in the file's metadata_props.
#include <cstdint>
#include <string>

namespace diva::train {

struct OnnxFileSummary {
  std::string path, config_name;
  int64_t bytes = 0, nodes = 0, weights = 0, step = 0, opset = 0;
};

OnnxFileSummary export_onnx_file(const std::string& checkpoint, const std::string& out);

}  // namespace diva::train

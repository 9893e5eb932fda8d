#pragma once
// A small MVNX writer for the importer's tests and the fuzz seed corpus (fuzz/make_corpus):
// the fields data::import_mvnx reads, in Xsens's Z-up frame. Depends on the library only.
#include <string>

#include "data/clip.h"

namespace diva::test {

struct MvnxWriteOptions {
  int version = 4;
  bool acc = true, contacts = true;
  std::string configuration = "FullBody";
  int drop_segment = -1;  // write only 22 segments
};

// Writes `c` to `path` (MVNX version o.version), returns the path.
std::string write_mvnx(const data::Clip& c, const std::string& path, const MvnxWriteOptions& o = {});

}  // namespace diva::test

// SPDX-License-Identifier: GPL-3.0-or-later
// Swapping a module, shown (issue #7): the example microscope of examples/custom_module, which
// knows nothing of filogen's code, is swapped in for a whole run through [modules] and for one
// step through `filogen rerun --binary`; the run's images must then come from it.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "common/h5.h"
#include "common/schema.h"
#include "tests/support/run_command.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

const fs::path kFilogen = FILOGEN_BIN_DIR "/filogen";
const fs::path kExample = FILOGEN_BIN_DIR "/filogen-example-microscope";
const fs::path kQuick = FILOGEN_SOURCE_DIR "/examples/quick.toml";
constexpr const char* kExampleName = "simple-microscope (example)";

std::string quote(const std::string& s) { return "'" + s + "'"; }

filogen::testing::CommandResult filogen(const std::string& args) {
  return filogen::testing::run_command(quote(kFilogen.string()) + " " + args);
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string image_module(const fs::path& image) {
  return filogen::h5::Reader(image, filogen::FileKind::image).provenance().module;
}

class CustomModule : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("filogen-custom-" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + "-" +
            std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }

  /// examples/quick.toml cut to 2 frames, with `modules_section` appended.
  fs::path params(const std::string& modules_section) {
    std::string text = read_text(kQuick);
    const std::string from = "t_lim_s = 80.0", to = "t_lim_s = 20.0";
    const auto pos = text.find(from);
    EXPECT_NE(pos, std::string::npos) << "examples/quick.toml changed: update this test";
    if (pos != std::string::npos) text.replace(pos, from.size(), to);
    const fs::path p = dir_ / "params.toml";
    std::ofstream(p) << text << "\n" << modules_section;
    return p;
  }
  fs::path out() const { return dir_ / "out"; }
  json manifest() const { return json::parse(read_text(out() / "manifest.json")); }

  fs::path dir_;
};

TEST_F(CustomModule, HelpWorksOnItsOwn) {
  const auto r = filogen::testing::run_command(quote(kExample.string()) + " --help");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("--texture"), std::string::npos) << r.output;
  EXPECT_EQ(filogen::testing::run_command(quote(kExample.string()) + " --bogus").exit_code, 2);
}

TEST_F(CustomModule, SwappedInForAWholeRunThroughModulesTable) {
  const fs::path p = params("[modules]\nmicroscope = \"" + kExample.string() + "\"\n");
  const auto run = filogen("run " + quote(p.string()) + " -o " + quote(out().string()));
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const json m = manifest();
  ASSERT_EQ(m["steps"].size(), 2u);
  for (int step = 0; step < 2; ++step) {
    const fs::path image = out() / "steps" / (step == 0 ? "0000" : "0001") / "image.h5";
    EXPECT_EQ(image_module(image), kExampleName) << image;
    EXPECT_EQ(fs::path(m["steps"][step]["modules"]["microscope"]["binary"].get<std::string>()), kExample);
    const auto v = filogen("validate " + quote(image.string()));
    EXPECT_EQ(v.exit_code, 0) << v.output;
    EXPECT_TRUE(fs::exists(out() / "images" / (step == 0 ? "t000.tif" : "t001.tif")));
    // The other modules are still the built-in ones.
    EXPECT_EQ(filogen::h5::Reader(out() / "steps" / (step == 0 ? "0000" : "0001") / "texture.h5",
                                  filogen::FileKind::texture)
                  .provenance()
                  .module,
              "filogen-texture");
  }
}

TEST_F(CustomModule, SwappedInForOneStepThroughRerunBinary) {
  const fs::path p = params("");
  const auto run = filogen("run " + quote(p.string()) + " -o " + quote(out().string()));
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const fs::path image1 = out() / "steps" / "0001" / "image.h5";
  ASSERT_EQ(image_module(image1), "filogen-microscope");

  const auto rerun = filogen("rerun " + quote(out().string()) + " --step 1 --module microscope --binary " +
                             quote(kExample.string()));
  ASSERT_EQ(rerun.exit_code, 0) << rerun.output;
  EXPECT_EQ(image_module(image1), kExampleName);
  EXPECT_EQ(image_module(out() / "steps" / "0000" / "image.h5"), "filogen-microscope");  // untouched
  const json rec = manifest()["steps"][1]["modules"]["microscope"];
  EXPECT_EQ(fs::path(rec["binary"].get<std::string>()), kExample);
  EXPECT_TRUE(rec["rerun"].get<bool>());
  const auto v = filogen("validate " + quote(image1.string()));
  EXPECT_EQ(v.exit_code, 0) << v.output;
  EXPECT_NE(v.output.find(kExampleName), std::string::npos) << v.output;
}

}  // namespace

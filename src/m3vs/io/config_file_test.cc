#include "m3vs/io/config_file.h"

#include <gtest/gtest.h>

#include "m3vs/util/errors.h"

namespace m3vs::io {
namespace {

// The same config in the three formats flattens to the same map.
TEST(ConfigFile, JsonYamlTomlAgree) {
  const FlatConfig json = ParseConfig(
      R"({"train": {"lr": 0.001, "milestones": [1, 3, 5, 7], "mode": "unsupervised"},
          "loss": {"ssim": {"enabled": false}}})",
      ConfigFormat::kJson,
      "a.json");
  const FlatConfig yaml = ParseConfig(
      "train:\n  lr: 0.001\n  milestones: [1, 3, 5, 7]\n  mode: unsupervised\n"
      "loss:\n  ssim:\n    enabled: false\n",
      ConfigFormat::kYaml,
      "a.yaml");
  const FlatConfig toml = ParseConfig(
      "[train]\nlr = 0.001\nmilestones = [1, 3, 5, 7]\nmode = \"unsupervised\"\n"
      "[loss.ssim]\nenabled = false\n",
      ConfigFormat::kToml,
      "a.toml");
  EXPECT_EQ(json.at("train.milestones"), "1,3,5,7");
  EXPECT_EQ(json.at("loss.ssim.enabled"), "false");
  EXPECT_EQ(json.at("train.mode"), "unsupervised");
  EXPECT_DOUBLE_EQ(std::stod(json.at("train.lr")), 0.001);
  for (const auto* other : {&yaml, &toml}) {
    ASSERT_EQ(other->size(), json.size());
    EXPECT_EQ(other->at("train.milestones"), "1,3,5,7");
    EXPECT_EQ(other->at("loss.ssim.enabled"), "false");
    EXPECT_EQ(other->at("train.mode"), "unsupervised");
    EXPECT_DOUBLE_EQ(std::stod(other->at("train.lr")), 0.001);
  }
}

TEST(ConfigFile, SyntaxErrorsNameTheLine) {
  try {
    ParseConfig("{\n\"a\": 1,\n\"b\": }\n", ConfigFormat::kJson, "bad.json");
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_EQ(e.line(), 3);
    EXPECT_NE(std::string(e.what()).find("bad.json:3"), std::string::npos);
  }
  EXPECT_THROW(ParseConfig("a: [1, 2\n", ConfigFormat::kYaml, "bad.yaml"), FormatError);
  EXPECT_THROW(ParseConfig("[a\nb = 1\n", ConfigFormat::kToml, "bad.toml"), FormatError);
  EXPECT_THROW(ConfigFormatFromPath("x.ini"), InvalidArgument);
}

// Found by fuzz/fuzz_config_yaml (fuzz/regressions/config_yaml/): an alias inside its own anchor
// makes yaml-cpp's node graph a cycle, and flattening it recursed until the stack overflowed.
// Deep nesting in JSON likewise stops at 64 levels with a FormatError.
TEST(ConfigFile, CyclicAliasesAndDeepNestingAreFormatErrors) {
  try {
    ParseConfig("model:\n  a: &x {b: 1, c: *x}\n", ConfigFormat::kYaml, "cycle.yaml");
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("cyclic alias"), std::string::npos) << e.what();
  }
  std::string deep_yaml, deep_json;
  for (int i = 0; i < 80; ++i) {
    deep_yaml += std::string(2 * i, ' ') + "k" + std::to_string(i) + ":\n";
    deep_json += "{\"k\": ";
  }
  deep_yaml += std::string(160, ' ') + "v: 1\n";
  deep_json += "1" + std::string(80, '}');
  EXPECT_THROW(ParseConfig(deep_yaml, ConfigFormat::kYaml, "deep.yaml"), FormatError);
  EXPECT_THROW(ParseConfig(deep_json, ConfigFormat::kJson, "deep.json"), FormatError);
  // 64 levels still parse (no m3vs config has more than 3).
  std::string ok_json;
  for (int i = 0; i < 60; ++i) ok_json += "{\"k\": ";
  ok_json += "1" + std::string(60, '}');
  EXPECT_EQ(ParseConfig(ok_json, ConfigFormat::kJson, "ok.json").size(), 1u);
}

// Found by fuzz/fuzz_config_json: a number that overflows a double escaped as nlohmann's
// out_of_range (406), not a FormatError (fuzz/regressions/config_json/).
TEST(ConfigFile, JsonNumberOverflowIsAFormatError) {
  try {
    ParseConfig("{\"train\": {\"lr\": 1e3081}}", ConfigFormat::kJson, "big.json");
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("number overflow"), std::string::npos) << e.what();
  }
}

TEST(ConfigFile, Overrides) {
  FlatConfig c = {{"train.lr", "0.001"}};
  ApplyOverrides({"train.lr=0.01", "model.normal_depth=false"}, &c);
  EXPECT_EQ(c.at("train.lr"), "0.01");
  EXPECT_EQ(c.at("model.normal_depth"), "false");
  EXPECT_THROW(ApplyOverrides({"novalue"}, &c), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::io

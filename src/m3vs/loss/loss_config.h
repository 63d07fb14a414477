// The flat config keys of the loss ("loss.photo.weight" -> "0.8"), as documented in docs/loss.md.
// Values are text, matching m3vs::io::FlatConfig (arrays comma-separated, booleans true/false),
// so a trainer can feed a parsed JSON/YAML/TOML config file straight in.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "m3vs/loss/loss_options.h"

namespace m3vs::loss {

// Sets one option. `key` must be one of LossConfigKeys(); throws InvalidArgument on an unknown key
// or a value that does not parse (the message names the key). Does not call Check().
void SetLossOption(const std::string& key, const std::string& value, LossOptions* options);

// Applies every key that starts with "loss." (other keys, e.g. "model.*", are ignored), in key
// order, except that "loss.preset" is applied first. Then calls options->Check().
void ApplyLossConfig(const std::map<std::string, std::string>& config, LossOptions* options);

// Every accepted key, sorted.
std::vector<std::string> LossConfigKeys();

}  // namespace m3vs::loss

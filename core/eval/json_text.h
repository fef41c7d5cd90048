#pragma once
// Small helpers for the evaluation reports' hand-written JSON.

#include <string>

namespace don::eval {

/// `value` with `decimals` digits after the point; "null" for NaN and infinities (JSON has none).
std::string JsonNumber(double value, int decimals = 4);

/// `text` with quotes and backslashes escaped, for use inside a JSON string.
std::string JsonEscape(const std::string& text);

}  // namespace don::eval

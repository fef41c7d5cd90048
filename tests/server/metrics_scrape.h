#pragma once
// Scraping the server's Prometheus endpoint (server/metrics.h) from tests and benches: a plain
// HTTP GET, a parser of the text exposition format, and `promtool check metrics`.

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace don::server::testing {

/// GET http://127.0.0.1:port/path; returns the whole response (status line, headers, body).
inline std::string HttpGet(int port, const std::string& path) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::string response;
  if (connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) == 0) {
    const std::string request = "GET " + path + " HTTP/1.1\r\nHost: localhost\r\n\r\n";
    if (send(fd, request.data(), request.size(), 0) == static_cast<ssize_t>(request.size())) {
      char buffer[4096];
      ssize_t got = 0;
      while ((got = recv(fd, buffer, sizeof(buffer), 0)) > 0) response.append(buffer, got);
    }
  }
  close(fd);
  return response;
}

inline std::string Body(const std::string& response) {
  const size_t end = response.find("\r\n\r\n");
  return end == std::string::npos ? "" : response.substr(end + 4);
}

/// One sample of the text exposition: name, labels, value.
struct Sample {
  std::string name;
  std::map<std::string, std::string> labels;
  double value = 0;
};

inline std::vector<Sample> ParseExposition(const std::string& text) {
  std::vector<Sample> samples;
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    if (line.empty() || line[0] == '#') continue;
    Sample sample;
    const size_t brace = line.find('{');
    const size_t space = line.rfind(' ');
    if (brace != std::string::npos && brace < space) {
      sample.name = line.substr(0, brace);
      const std::string labels = line.substr(brace + 1, line.rfind('}') - brace - 1);
      size_t at = 0;
      while (at < labels.size()) {  // name="value" pairs; our values hold no quotes
        const size_t equals = labels.find('=', at);
        const size_t close = labels.find('"', equals + 2);
        sample.labels[labels.substr(at, equals - at)] =
            labels.substr(equals + 2, close - equals - 2);
        at = close + 2;  // past `",`
      }
    } else {
      sample.name = line.substr(0, space);
    }
    sample.value = std::strtod(line.c_str() + space + 1, nullptr);
    samples.push_back(std::move(sample));
  }
  return samples;
}

/// Whether `sample` is named `name` and its labels include `labels`.
inline bool Matches(const Sample& sample, const std::string& name,
                    const std::map<std::string, std::string>& labels) {
  if (sample.name != name) return false;
  for (const auto& [key, value] : labels) {
    const auto found = sample.labels.find(key);
    if (found == sample.labels.end() || found->second != value) return false;
  }
  return true;
}

/// The value of the sample `name` whose labels include `labels`; NaN if there is none.
inline double Value(const std::vector<Sample>& samples, const std::string& name,
                    const std::map<std::string, std::string>& labels = {}) {
  for (const Sample& sample : samples) {
    if (Matches(sample, name, labels)) return sample.value;
  }
  return std::nan("");
}

/// `promtool check metrics` on `text`: "" if it passes, its complaint otherwise, "skip" if
/// promtool is not installed.
inline std::string PromtoolCheck(const std::string& text, const std::filesystem::path& dir) {
  if (std::system("command -v promtool > /dev/null 2>&1") != 0) return "skip";
  const std::filesystem::path input = dir / "metrics.txt", output = dir / "promtool.txt";
  std::ofstream(input) << text;
  const int status = std::system(
      ("promtool check metrics < " + input.string() + " > " + output.string() + " 2>&1").c_str());
  std::ifstream in(output);
  std::stringstream complaint;
  complaint << in.rdbuf();
  return status == 0 ? "" : "promtool: " + complaint.str();
}

/// The sum of every sample `name` whose labels include `labels` (0 if there is none).
inline double Sum(const std::vector<Sample>& samples, const std::string& name,
                  const std::map<std::string, std::string>& labels = {}) {
  double sum = 0;
  for (const Sample& sample : samples) {
    if (Matches(sample, name, labels)) sum += sample.value;
  }
  return sum;
}

}  // namespace don::server::testing

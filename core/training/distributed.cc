#include "core/training/distributed.h"

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#include <torch/torch.h>

#include <chrono>
#include <cstdlib>
#include <exception>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"

namespace don::training {

absl::StatusOr<RendezvousAddress> ParseRendezvous(const std::string& text) {
  const size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "rendezvous '", text, "' is not HOST:PORT (e.g. 127.0.0.1:29500 or node0:29500)"));
  }
  RendezvousAddress address;
  address.host = text.substr(0, colon);
  if (address.host.front() == '[' && address.host.back() == ']') {
    address.host = address.host.substr(1, address.host.size() - 2);  // [IPv6]:PORT
  } else if (address.host.find(':') != std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("rendezvous '", text, "': write an IPv6 host in brackets, [::1]:29500"));
  }
  if (!absl::SimpleAtoi(text.substr(colon + 1), &address.port) || address.port < 1 ||
      address.port > 65535 || address.host.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "rendezvous '", text, "': the port '", text.substr(colon + 1),
        "' is not a number in 1..65535"));
  }
  return address;
}

absl::Status ValidateDistributedOptions(const DistributedOptions& o) {
  if (o.world_size < 1) {
    return absl::InvalidArgumentError(absl::StrCat("world size ", o.world_size, " < 1"));
  }
  if (o.rank < 0 || o.rank >= o.world_size) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "rank %d outside 0..%d (world size %d)", o.rank, o.world_size - 1, o.world_size));
  }
  if (!(o.timeout_s > 0)) {
    return absl::InvalidArgumentError(absl::StrCat("distributed timeout ", o.timeout_s, " s <= 0"));
  }
  if (o.world_size > 1) {
    if (o.rendezvous.empty()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "world size ", o.world_size, " needs a rendezvous HOST:PORT (rank 0's address)"));
    }
    DON_ASSIGN_OR_RETURN(const RendezvousAddress address, ParseRendezvous(o.rendezvous));
    (void)address;
  }
  return absl::OkStatus();
}

namespace {

using Milliseconds = std::chrono::milliseconds;

Milliseconds ToMilliseconds(double seconds) {
  return Milliseconds(static_cast<int64_t>(seconds * 1000.0));
}

bool IsLoopback(const std::string& host) {
  return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
}

// A Gloo failure as a status: timeouts are DEADLINE_EXCEEDED, the rest (a closed connection:
// a rank died) UNAVAILABLE.
absl::Status CollectiveError(const std::string& operation, double timeout_s,
                             const std::exception& e) {
  const std::string message = e.what();
  const bool timed_out = message.find("imeout") != std::string::npos ||
                         message.find("imed out") != std::string::npos;
  const std::string text = absl::StrFormat(
      "%s failed: %s (another rank died, hung or lost its network; every collective waits at "
      "most %g s; rank 0's last checkpoint is where a rerun resumes): %s",
      operation, timed_out ? "timed out" : "connection to another rank lost", timeout_s,
      message.substr(0, message.find('\n')));
  return timed_out ? absl::DeadlineExceededError(text) : absl::UnavailableError(text);
}

}  // namespace

struct DataParallelGroup::Impl {
  DistributedOptions options;
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> group;
  torch::Tensor bucket;  // fp32, parameters' numel + statistics
  double allreduce_seconds = 0;

  // Runs a collective to its end, converting Gloo's exceptions.
  absl::Status Wait(const c10::intrusive_ptr<c10d::Work>& work, const std::string& operation) {
    try {
      work->wait(ToMilliseconds(options.timeout_s));
      return absl::OkStatus();
    } catch (const std::exception& e) {
      return CollectiveError(operation, options.timeout_s, e);
    }
  }
  absl::Status BroadcastTensor(torch::Tensor tensor, const std::string& operation) {
    std::vector<at::Tensor> list{tensor};
    c10d::BroadcastOptions o;
    o.timeout = ToMilliseconds(options.timeout_s);
    try {
      return Wait(group->broadcast(list, o), operation);
    } catch (const std::exception& e) {
      return CollectiveError(operation, options.timeout_s, e);
    }
  }
  absl::Status AllReduceSum(torch::Tensor tensor, const std::string& operation) {
    std::vector<at::Tensor> list{tensor};
    c10d::AllreduceOptions o;
    o.timeout = ToMilliseconds(options.timeout_s);
    try {
      return Wait(group->allreduce(list, o), operation);
    } catch (const std::exception& e) {
      return CollectiveError(operation, options.timeout_s, e);
    }
  }
};

absl::StatusOr<std::unique_ptr<DataParallelGroup>> DataParallelGroup::Create(
    const DistributedOptions& options) {
  DON_RETURN_IF_ERROR(ValidateDistributedOptions(options));
  if (options.world_size < 2) {
    return absl::InvalidArgumentError("a data-parallel group needs world size >= 2");
  }
  DON_ASSIGN_OR_RETURN(const RendezvousAddress address, ParseRendezvous(options.rendezvous));
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  const Milliseconds timeout = ToMilliseconds(options.timeout_s);
  try {
    c10d::TCPStoreOptions store_options;
    store_options.port = static_cast<uint16_t>(address.port);
    store_options.isServer = options.rank == 0;
    store_options.numWorkers = options.world_size;
    store_options.waitWorkers = true;
    store_options.timeout = timeout;
    impl->store = c10::make_intrusive<c10d::TCPStore>(address.host, store_options);
  } catch (const std::exception& e) {
    const std::string message = e.what();
    return absl::UnavailableError(absl::StrFormat(
        "rendezvous at %s (rank %d of %d) failed within %g s: %s%s", options.rendezvous,
        options.rank, options.world_size, options.timeout_s,
        message.substr(0, message.find('\n')),
        options.rank == 0 ? " (rank 0 listens on that port: is it free, and did every rank start?)"
                          : " (is rank 0 running and listening there?)"));
  }
  try {
    auto gloo_options = c10d::ProcessGroupGloo::Options::create(timeout);
    const char* interface = std::getenv("GLOO_SOCKET_IFNAME");
    if (IsLoopback(address.host)) {
      gloo_options->devices.push_back(
          c10d::ProcessGroupGloo::createDeviceForHostname(address.host));
    } else if (interface != nullptr && *interface != '\0') {
      gloo_options->devices.push_back(
          c10d::ProcessGroupGloo::createDeviceForInterface(interface));
    } else {
      gloo_options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    }
    gloo_options->threads = 1;  // one collective at a time; compute threads are the trainer's
    impl->group = c10::make_intrusive<c10d::ProcessGroupGloo>(impl->store, options.rank,
                                                              options.world_size, gloo_options);
  } catch (const std::exception& e) {
    const std::string message = e.what();
    return absl::UnavailableError(absl::StrFormat(
        "connecting rank %d to the other %d ranks (rendezvous %s) failed within %g s: %s",
        options.rank, options.world_size - 1, options.rendezvous, options.timeout_s,
        message.substr(0, message.find('\n'))));
  }
  return std::unique_ptr<DataParallelGroup>(new DataParallelGroup(std::move(impl)));
}

DataParallelGroup::DataParallelGroup(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
DataParallelGroup::~DataParallelGroup() = default;

int DataParallelGroup::rank() const { return impl_->options.rank; }
int DataParallelGroup::world_size() const { return impl_->options.world_size; }
double DataParallelGroup::allreduce_seconds() const { return impl_->allreduce_seconds; }
int64_t DataParallelGroup::bucket_bytes() const {
  return impl_->bucket.defined() ? impl_->bucket.numel() * 4 : 0;
}

absl::Status DataParallelGroup::Broadcast(const std::vector<at::Tensor>& tensors,
                                          const std::string& what) {
  torch::NoGradGuard no_grad;
  // The layout first: rank 0's count and sizes, compared everywhere; then every rank learns
  // whether all agreed (a sum of mismatches), so that all fail together.
  int64_t numel = 0;
  for (const auto& t : tensors) numel += t.numel();
  torch::Tensor layout = torch::tensor({static_cast<int64_t>(tensors.size()), numel});
  const torch::Tensor mine = layout.clone();
  DON_RETURN_IF_ERROR(impl_->BroadcastTensor(layout, absl::StrCat("broadcast of ", what)));
  torch::Tensor mismatch = torch::tensor({layout.equal(mine) ? 0.f : 1.f});
  DON_RETURN_IF_ERROR(impl_->AllReduceSum(mismatch, absl::StrCat("broadcast of ", what)));
  if (mismatch.item<float>() > 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the ranks' %s differ: rank 0 has %d tensors of %d values, rank %d has %d of %d "
        "(every rank must build the same network: same --backbone, --decoder, --dim)",
        what, layout[0].item<int64_t>(), layout[1].item<int64_t>(), rank(),
        mine[0].item<int64_t>(), mine[1].item<int64_t>()));
  }
  for (const auto& t : tensors) {
    torch::Tensor dense = t.contiguous();
    DON_RETURN_IF_ERROR(impl_->BroadcastTensor(dense, absl::StrCat("broadcast of ", what)));
    if (!dense.is_same(t)) const_cast<at::Tensor&>(t).copy_(dense);
  }
  return absl::OkStatus();
}

absl::Status DataParallelGroup::BroadcastBytes(std::string* bytes, const std::string& what) {
  torch::Tensor size = torch::tensor({static_cast<int64_t>(bytes->size())});
  DON_RETURN_IF_ERROR(impl_->BroadcastTensor(size, absl::StrCat("broadcast of ", what)));
  bytes->resize(static_cast<size_t>(size.item<int64_t>()));
  if (bytes->empty()) return absl::OkStatus();
  torch::Tensor data = torch::from_blob(bytes->data(), {static_cast<int64_t>(bytes->size())},
                                        torch::kUInt8);
  return impl_->BroadcastTensor(data, absl::StrCat("broadcast of ", what));
}

absl::Status DataParallelGroup::AverageGradients(const std::vector<at::Tensor>& parameters,
                                                 std::vector<double>* statistics, int step) {
  torch::NoGradGuard no_grad;
  int64_t numel = 0;
  for (const auto& p : parameters) numel += p.numel();
  const int64_t total = numel + static_cast<int64_t>(statistics->size());
  if (!impl_->bucket.defined() || impl_->bucket.numel() != total) {
    impl_->bucket = torch::zeros({total}, torch::kFloat32);
  }
  torch::Tensor& bucket = impl_->bucket;
  // Gather: each gradient into its slice (viewed in the parameter's sizes, so that any memory
  // format, e.g. channels-last weights under bf16, copies element by element).
  int64_t offset = 0;
  for (const auto& p : parameters) {
    torch::Tensor slice = bucket.narrow(0, offset, p.numel()).view(p.sizes());
    if (p.grad().defined()) {
      slice.copy_(p.grad());
    } else {
      slice.zero_();
    }
    offset += p.numel();
  }
  float* values = bucket.data_ptr<float>() + numel;
  for (size_t i = 0; i < statistics->size(); ++i) values[i] = static_cast<float>((*statistics)[i]);

  const auto start = std::chrono::steady_clock::now();
  DON_RETURN_IF_ERROR(impl_->AllReduceSum(
      bucket, absl::StrFormat("all-reduce of the gradients at step %d (rank %d of %d)", step + 1,
                              rank(), world_size())));
  impl_->allreduce_seconds +=
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  bucket.mul_(1.0 / world_size());
  offset = 0;
  for (const auto& p : parameters) {
    if (p.grad().defined()) {
      const_cast<at::Tensor&>(p).mutable_grad().copy_(
          bucket.narrow(0, offset, p.numel()).view(p.sizes()));
    }
    offset += p.numel();
  }
  for (size_t i = 0; i < statistics->size(); ++i) (*statistics)[i] = values[i];
  return absl::OkStatus();
}

}  // namespace don::training

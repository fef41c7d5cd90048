// CalibrationService against the don_server executable: a simulated wrist camera mounted 8 mm
// and 1.5 degrees off its nominal extrinsics (--sim_mount_error_mm/_deg), a Calibrate job that
// recovers the mount, stores it (<data_dir>/calibration/hand_eye.json) and applies it to the
// robot, the calibration applied again after a restart, and the error paths.

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>

#include "core/calib/robot_calibration.h"
#include "core/sim_robot/sim_robot.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/calibration.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/robot.grpc.pb.h"
#include "server/proto_convert.h"
#include "tests/server/server_process.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;
using ::testing::HasSubstr;
using testing::ServerProcess;

constexpr double kDeg = M_PI / 180.0;
const std::vector<std::string> kMountFlags = {"--sim_mount_error_mm=8", "--sim_mount_error_deg=1.5",
                                              "--sim_mount_seed=3"};

class CalibrationServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() /
            ("don_calibration_" + std::to_string(getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override {
    server_.reset();
    fs::remove_all(root_);
  }

  void StartServer(const std::vector<std::string>& flags = kMountFlags) {
    server_ = std::make_unique<ServerProcess>(root_ / "data", root_ / "server.log", flags);
    ASSERT_GT(server_->port(), 0) << Log();
    auto channel = server_->Channel();
    calibration_ = v1::CalibrationService::NewStub(channel);
    robot_ = v1::RobotService::NewStub(channel);
    jobs_ = v1::JobService::NewStub(channel);
  }
  std::string Log() const {
    std::ifstream in(root_ / "server.log");
    return std::string(std::istreambuf_iterator<char>(in), {});
  }

  /// Submits Calibrate and waits for the job to end.
  v1::Job Calibrate(const v1::CalibrateRequest& request = {}) {
    grpc::ClientContext context;
    v1::Job job;
    const grpc::Status status = calibration_->Calibrate(&context, request, &job);
    EXPECT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(job.type(), v1::JOB_TYPE_CALIBRATE_HAND_EYE);
    for (int i = 0; i < 6000 && job.state() < v1::JOB_STATE_SUCCEEDED; ++i) {
      std::this_thread::sleep_for(milliseconds(10));
      grpc::ClientContext get_context;
      v1::GetJobRequest get;
      get.set_name(job.name());
      EXPECT_TRUE(jobs_->GetJob(&get_context, get, &job).ok());
    }
    return job;
  }
  grpc::Status GetCalibration(v1::HandEyeCalibration* calibration) {
    grpc::ClientContext context;
    return calibration_->GetCalibration(&context, {}, calibration);
  }
  v1::RobotStatus RobotStatus() {
    grpc::ClientContext context;
    v1::RobotStatus status;
    EXPECT_TRUE(robot_->GetStatus(&context, {}, &status).ok());
    return status;
  }
  static geometry::RigidTransform Pose(const v1::Pose& pose) {
    return PoseFromProto(&pose, "pose").value();
  }

  fs::path root_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<v1::CalibrationService::Stub> calibration_;
  std::unique_ptr<v1::RobotService::Stub> robot_;
  std::unique_ptr<v1::JobService::Stub> jobs_;
};

TEST_F(CalibrationServerTest, RecoversTheMountStoresAppliesAndReappliesItAfterARestart) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  const geometry::RigidTransform X_EC_nominal = robot::SimRobotOptions::DefaultX_EC();
  // The mount the flags give the simulated camera.
  const geometry::RigidTransform X_EC_true =
      calib::PerturbedMount(X_EC_nominal, 0.008, 1.5 * kDeg, 3);
  v1::HandEyeCalibration none;
  EXPECT_EQ(GetCalibration(&none).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_TRUE(Pose(RobotStatus().x_ec()).isApprox(X_EC_nominal, 1e-9));

  const v1::Job job = Calibrate();
  ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString() << Log();
  ASSERT_TRUE(job.has_calibration());
  const v1::HandEyeCalibration& result = job.calibration();
  const geometry::RigidTransform X_EC = Pose(result.x_ec());
  const double rotation_error_deg = geometry::RotationAngleBetween(X_EC, X_EC_true) / kDeg;
  const double translation_error_mm = geometry::TranslationBetween(X_EC, X_EC_true) * 1e3;
  std::printf(
      "calibrated at 160x120: error %.3f deg %.2f mm (nominal 1.5 deg 8 mm), 1-sigma "
      "%.3f deg %.2f mm, rms %.3f px, %d/%d views\n",
      rotation_error_deg, translation_error_mm, result.rotation_std_total_deg(),
      result.translation_std_total_mm(), result.rms_px(), result.views_used(),
      result.views_planned());
  EXPECT_LT(rotation_error_deg, 0.5);
  EXPECT_LT(translation_error_mm, 3.0);
  EXPECT_TRUE(Pose(result.x_ec_before()).isApprox(X_EC_nominal, 1e-9));
  EXPECT_NEAR(result.change_rotation_deg(), 1.5, 0.5);
  EXPECT_NEAR(result.change_translation_mm(), 8.0, 3.0);
  EXPECT_EQ(result.views_planned(), 16);
  EXPECT_GE(result.views_used(), 12);
  EXPECT_GT(result.rms_px(), 0);
  EXPECT_LT(result.rms_px(), 0.5);
  EXPECT_GT(result.rotation_std_total_deg(), 0);
  EXPECT_GT(result.translation_std_total_mm(), 0);
  EXPECT_EQ(result.board().inner_cols(), 9);
  EXPECT_EQ(result.board().square_size_mm(), 30);
  EXPECT_EQ(result.camera().width(), 160);
  EXPECT_EQ(result.job(), job.name());

  // Stored (readable JSON with the proto's field names) and in use.
  v1::HandEyeCalibration stored;
  ASSERT_TRUE(GetCalibration(&stored).ok());
  EXPECT_EQ(stored.SerializeAsString(), result.SerializeAsString());
  std::ifstream file(root_ / "data" / "calibration" / "hand_eye.json");
  const std::string text((std::istreambuf_iterator<char>(file)), {});
  EXPECT_THAT(text, HasSubstr("\"X_EC\""));
  EXPECT_THAT(text, HasSubstr("\"rms_px\""));
  const v1::RobotStatus status = RobotStatus();
  EXPECT_TRUE(Pose(status.x_ec()).isApprox(X_EC, 1e-9));
  grpc::ClientContext capture_context;
  v1::CaptureResponse frame;
  ASSERT_TRUE(robot_->Capture(&capture_context, {}, &frame).ok());
  EXPECT_TRUE(Pose(frame.x_wc()).isApprox(Pose(status.x_we()) * X_EC, 1e-9));

  // A second calibration keeps the first as the previous one.
  ASSERT_EQ(Calibrate().state(), v1::JOB_STATE_SUCCEEDED);
  EXPECT_TRUE(fs::exists(root_ / "data" / "calibration" / "hand_eye.previous.json"));
  ASSERT_TRUE(GetCalibration(&stored).ok());
  const geometry::RigidTransform X_EC_second = Pose(stored.x_ec());
  EXPECT_TRUE(Pose(stored.x_ec_before()).isApprox(X_EC, 1e-9));  // calibrated from the first
  EXPECT_LT(geometry::RotationAngleBetween(X_EC_second, X_EC_true) / kDeg, 0.5);

  // After a restart the server applies the stored calibration before anything moves.
  EXPECT_EQ(server_->Signal(SIGTERM), 0) << Log();
  ASSERT_NO_FATAL_FAILURE(StartServer());
  EXPECT_TRUE(Pose(RobotStatus().x_ec()).isApprox(X_EC_second, 1e-9));
  v1::HandEyeCalibration reloaded;
  ASSERT_TRUE(GetCalibration(&reloaded).ok());
  EXPECT_EQ(reloaded.SerializeAsString(), stored.SerializeAsString());
  EXPECT_THAT(Log(), HasSubstr("event=calibration_applied"));
}

TEST_F(CalibrationServerTest, ErrorsAreClearAndStoreNothing) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  // E-stopped: the job fails with FAILED_PRECONDITION.
  {
    grpc::ClientContext context;
    v1::RobotStatus status;
    ASSERT_TRUE(robot_->EStop(&context, {}, &status).ok());
  }
  v1::Job job = Calibrate();
  EXPECT_EQ(job.state(), v1::JOB_STATE_FAILED) << job.DebugString();
  EXPECT_EQ(job.error().code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
  EXPECT_THAT(job.error().message(), HasSubstr("e-stopped"));
  {
    grpc::ClientContext context;
    v1::RobotStatus status;
    ASSERT_TRUE(robot_->Reset(&context, {}, &status).ok());
  }
  // The board is not where the request says: no view sees it.
  v1::CalibrateRequest elsewhere;
  elsewhere.mutable_board_center_w()->set_x(0.6);
  elsewhere.mutable_board_center_w()->set_y(0.7);
  job = Calibrate(elsewhere);
  EXPECT_EQ(job.state(), v1::JOB_STATE_FAILED) << job.DebugString();
  EXPECT_EQ(job.error().code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
  EXPECT_THAT(job.error().message(),
              HasSubstr("chessboard (30.0 mm squares) was found in none of the 16 views"));
  // Requests out of range are refused before any job, naming the field.
  struct BadRequest {
    std::function<void(v1::CalibrateRequest*)> set;
    std::string field;
  };
  for (const BadRequest& bad : std::vector<BadRequest>{
           {[](v1::CalibrateRequest* r) { r->set_view_count(3); }, "view_count"},
           {[](v1::CalibrateRequest* r) { r->mutable_board()->set_inner_cols(2); },
            "board.inner_cols"},
           {[](v1::CalibrateRequest* r) { r->mutable_board()->set_square_size_mm(1); },
            "board.square_size_mm"},
           {[](v1::CalibrateRequest* r) { r->mutable_board()->set_inner_rows(7); }, "board:"},
           {[](v1::CalibrateRequest* r) { r->mutable_board_center_w()->set_x(NAN); },
            "board_center_W"}}) {
    v1::CalibrateRequest request;
    bad.set(&request);
    grpc::ClientContext context;
    v1::Job ignored;
    const grpc::Status status = calibration_->Calibrate(&context, request, &ignored);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad.field;
    EXPECT_THAT(status.error_message(), HasSubstr(bad.field));
  }
  // Nothing stored, nothing applied.
  v1::HandEyeCalibration none;
  EXPECT_EQ(GetCalibration(&none).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_TRUE(Pose(RobotStatus().x_ec()).isApprox(robot::SimRobotOptions::DefaultX_EC(), 1e-9));
}

TEST_F(CalibrationServerTest, ADamagedCalibrationFileStopsTheServerNamingIt) {
  fs::create_directories(root_ / "data" / "calibration");
  std::ofstream(root_ / "data" / "calibration" / "hand_eye.json") << "{\"X_EC\": 5}";
  ServerProcess server(root_ / "data", root_ / "server.log");
  EXPECT_EQ(server.port(), 0);
  EXPECT_EQ(server.exit_status(), 1);
  EXPECT_THAT(Log(), HasSubstr("hand_eye.json cannot be read"));
  // And bad mount flags are a usage error.
  ServerProcess bad(root_ / "data2", root_ / "server.log", {"--sim_mount_error_mm=-1"});
  EXPECT_EQ(bad.exit_status(), 2);
  EXPECT_THAT(Log(), HasSubstr("--sim_mount_error_mm"));
}

}  // namespace
}  // namespace don::server

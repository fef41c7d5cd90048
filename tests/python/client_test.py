#!/usr/bin/python3
"""A Python client of don_server (issue 7): stubs generated with protoc + grpc_python_plugin,
Debian's python3-grpcio, a real server on a loopback port.

Checks the standard health service (overall and per service), lists the services by server
reflection (grpc.reflection.v1alpha), trains a tiny model through TrainingService (carrying the
server's bearer token, which the test server requires) and calls ComputeDescriptors on an
uploaded image, checking the returned tensor's shape, dtype and values.

Run by ctest (tests/python/CMakeLists.txt):
  /usr/bin/python3 client_test.py --server=don_server --make-test-data=make_test_data --stubs=DIR
"""

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import unittest

import numpy as np

ARGS = None
TOKEN = "python-client-test-token-0123456789"
DON_SERVICES = [
    "don.v1.RobotService", "don.v1.SceneService", "don.v1.JobService",
    "don.v1.TrainingService", "don.v1.ModelService", "don.v1.DescriptorService",
    "don.v1.GraspingService",
]


def import_stubs(path):
    sys.path.insert(0, path)
    global grpc, health_pb2, health_pb2_grpc, reflection_pb2, reflection_pb2_grpc
    global common_pb2, descriptors_pb2, descriptors_pb2_grpc, jobs_pb2, training_pb2
    global training_pb2_grpc, scenes_pb2, scenes_pb2_grpc
    import grpc
    from grpc_standard import health_pb2, health_pb2_grpc, reflection_pb2, reflection_pb2_grpc
    from proto.don.v1 import common_pb2, descriptors_pb2, descriptors_pb2_grpc, jobs_pb2
    from proto.don.v1 import training_pb2, training_pb2_grpc, scenes_pb2, scenes_pb2_grpc


class ServerTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.root = tempfile.mkdtemp(prefix="don_python_client_")
        data = os.path.join(cls.root, "data")
        made = subprocess.run([ARGS.make_test_data, data, "2"], capture_output=True, text=True)
        if made.returncode != 0:
            raise RuntimeError("make_test_data failed: " + made.stderr)
        cls.scenes = made.stdout.split()
        token_file = os.path.join(cls.root, "token")
        with open(token_file, "w") as out:
            out.write(TOKEN + "\n")
        port_file = os.path.join(cls.root, "port")
        cls.log = open(os.path.join(cls.root, "server.log"), "w")
        cls.server = subprocess.Popen(
            [ARGS.server, "--data_dir=" + data, "--address=127.0.0.1:0",
             "--camera_scale=0.25", "--shutdown_grace_s=0", "--port_file=" + port_file,
             "--token_file=" + token_file],
            stderr=cls.log)
        deadline = time.time() + 180
        port = 0
        while time.time() < deadline and cls.server.poll() is None:
            try:
                with open(port_file) as f:
                    port = int(f.read().strip() or 0)
            except (OSError, ValueError):
                port = 0
            if port:
                break
            time.sleep(0.05)
        if not port:
            raise RuntimeError("don_server did not start: " + cls.server_log())
        cls.channel = grpc.insecure_channel(
            "127.0.0.1:%d" % port,
            options=[("grpc.max_receive_message_length", 64 << 20)])
        grpc.channel_ready_future(cls.channel).result(timeout=60)

    @classmethod
    def tearDownClass(cls):
        cls.channel.close()
        cls.server.send_signal(signal.SIGTERM)
        try:
            cls.server.wait(timeout=60)
        except subprocess.TimeoutExpired:
            cls.server.kill()
        cls.log.close()
        shutil.rmtree(cls.root, ignore_errors=True)

    @classmethod
    def server_log(cls):
        cls.log.flush()
        with open(os.path.join(cls.root, "server.log")) as f:
            return f.read()

    def test_health_overall_and_per_service(self):
        health = health_pb2_grpc.HealthStub(self.channel)
        for service in [""] + DON_SERVICES:
            reply = health.Check(health_pb2.HealthCheckRequest(service=service), timeout=30)
            self.assertEqual(reply.status, health_pb2.HealthCheckResponse.SERVING, service)
        with self.assertRaises(grpc.RpcError) as caught:
            health.Check(health_pb2.HealthCheckRequest(service="don.v1.NoSuchService"),
                         timeout=30)
        self.assertEqual(caught.exception.code(), grpc.StatusCode.NOT_FOUND)

    def test_reflection_lists_every_service(self):
        reflection = reflection_pb2_grpc.ServerReflectionStub(self.channel)
        requests = [
            reflection_pb2.ServerReflectionRequest(list_services=""),
            reflection_pb2.ServerReflectionRequest(
                file_containing_symbol="don.v1.DescriptorService"),
        ]
        replies = list(reflection.ServerReflectionInfo(iter(requests), timeout=30))
        self.assertEqual(len(replies), 2)
        listed = {s.name for s in replies[0].list_services_response.service}
        for service in DON_SERVICES + ["grpc.health.v1.Health",
                                       "grpc.reflection.v1alpha.ServerReflection"]:
            self.assertIn(service, listed)
        # The descriptor file of a service comes back as a FileDescriptorProto.
        from google.protobuf import descriptor_pb2
        files = replies[1].file_descriptor_response.file_descriptor_proto
        self.assertGreater(len(files), 0)
        names = set()
        for serialized in files:
            proto = descriptor_pb2.FileDescriptorProto.FromString(serialized)
            names.add(proto.name)
        self.assertIn("proto/don/v1/descriptors.proto", names)

    def test_mutating_call_needs_the_token(self):
        training = training_pb2_grpc.TrainingServiceStub(self.channel)
        request = training_pb2.SubmitTrainingRequest(scenes=self.scenes, preset="cpu-default")
        with self.assertRaises(grpc.RpcError) as caught:
            training.SubmitTraining(request, timeout=30)
        self.assertEqual(caught.exception.code(), grpc.StatusCode.UNAUTHENTICATED)
        self.assertIn("authorization: Bearer <token>", caught.exception.details())
        # Read-only calls need none.
        scenes = scenes_pb2_grpc.SceneServiceStub(self.channel)
        listed = scenes.ListScenes(scenes_pb2.ListScenesRequest(), timeout=30)
        self.assertEqual(sorted(s.name for s in listed.scenes), sorted(self.scenes))

    def test_compute_descriptors_of_an_uploaded_image(self):
        training = training_pb2_grpc.TrainingServiceStub(self.channel)
        overrides = training_pb2.TrainingOverrides(
            steps=4, image_width=64, descriptor_dim=3, backbone="resnet18", pairs_per_step=1,
            matches_per_pair=200, checkpoint_every=2, min_pair_distance_m=0.05, seed=3)
        request = training_pb2.SubmitTrainingRequest(
            request_id="python-client-test", scenes=self.scenes, preset="cpu-default",
            overrides=overrides)
        metadata = [("authorization", "Bearer " + TOKEN)]
        job = training.SubmitTraining(request, timeout=60, metadata=metadata)
        deadline = time.time() + 600
        while job.state < jobs_pb2.JOB_STATE_SUCCEEDED and time.time() < deadline:
            time.sleep(0.2)
            job = training.GetTraining(training_pb2.GetTrainingRequest(name=job.name), timeout=30)
        self.assertEqual(job.state, jobs_pb2.JOB_STATE_SUCCEEDED, str(job))
        model = job.training.model
        self.assertTrue(model.startswith("models/"), model)

        width, height = 64, 48
        rgb = np.random.default_rng(7).integers(0, 256, (height, width, 3), dtype=np.uint8)
        image = common_pb2.Image(width=width, height=height,
                                 encoding=common_pb2.Image.ENCODING_RGB8, data=rgb.tobytes())
        descriptors = descriptors_pb2_grpc.DescriptorServiceStub(self.channel)
        reply = descriptors.ComputeDescriptors(
            descriptors_pb2.ComputeDescriptorsRequest(
                model=model, image=descriptors_pb2.ImageSource(image=image)),
            timeout=120)
        self.assertEqual(reply.model, model)
        tensor = reply.descriptors
        self.assertEqual(list(tensor.shape), [height, width, 3])
        self.assertEqual(tensor.dtype, common_pb2.DTYPE_FLOAT32)
        self.assertEqual(len(tensor.data), height * width * 3 * 4)
        values = np.frombuffer(tensor.data, dtype="<f4").reshape(height, width, 3)
        self.assertTrue(np.all(np.isfinite(values)))
        # A real descriptor image: it varies over the image.
        self.assertGreater(float(values.std(axis=(0, 1)).min()), 0.0)

        # A wrong image size is INVALID_ARGUMENT naming the field.
        bad = common_pb2.Image(width=width, height=height,
                               encoding=common_pb2.Image.ENCODING_RGB8, data=b"\0" * 10)
        with self.assertRaises(grpc.RpcError) as caught:
            descriptors.ComputeDescriptors(
                descriptors_pb2.ComputeDescriptorsRequest(
                    model=model, image=descriptors_pb2.ImageSource(image=bad)),
                timeout=60)
        self.assertEqual(caught.exception.code(), grpc.StatusCode.INVALID_ARGUMENT)
        self.assertIn("image.image.data", caught.exception.details())


def main():
    global ARGS
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--server", required=True)
    parser.add_argument("--make-test-data", required=True)
    parser.add_argument("--stubs", required=True)
    ARGS, rest = parser.parse_known_args()
    import_stubs(ARGS.stubs)
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)


if __name__ == "__main__":
    main()

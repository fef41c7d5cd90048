// `don`: the local command-line tool (no server needed).
//
//   don objects [--category C]            list the simulator's object library
//   don collect --out DIR --objects A,B   scan scenes with the simulated robot
//   don train / don evaluate               training and correspondence evaluation

#include <cstdio>
#include <cstring>
#include <iostream>

#include "core/common/allocator_policy.h"
#include "tools/commands.h"

namespace {

void PrintUsage() {
  std::fprintf(stderr,
               "usage: don <command> [flags]\n"
               "commands:\n"
               "  objects  [--category C] [--textured]    list simulator objects\n"
               "  collect  --out DIR --objects A[,B...] [--scenes N] [--objects-per-scene K]\n"
               "           [--deformation 0..1] [--duration-s S] [--seed N]\n"
               "                                          scan scenes with the simulated robot\n"
               "  process  --scene DIR | --scenes-root DIR [--voxel-mm V] [--force]\n"
               "                                          fusion, rendered depth, object masks\n"
               "  train    --scenes A,B | --scenes-root DIR --out DIR [--preset P] [--steps N]\n"
               "           [--width W] [--crop W] [--dim D] [--backbone resnet18|resnet34] [--loss L]\n"
               "           [--device cpu|cuda|cuda:N] [--precision bf16|fp32]\n"
               "                                          self-supervised training\n"
               "  evaluate --scenes A,B | --scenes-root DIR --models M1,M2 [--untrained]\n"
               "           [--object NAME] [--pairs N] [--json FILE]\n"
               "                                          correspondence metrics (sim ground truth)\n"
               "  scatter  --model M --scenes A,B,C [--pixels N] [--out PNG]\n"
               "                                          each object's place in descriptor space\n"
               "  keypoints [--objects A,B | --category C] --out DIR [--deformation S]\n"
               "                                          draw the objects' cross-instance keypoints\n"
               "  grasp    --model M --reference-scene DIR --reference-frame N --pixel U,V\n"
               "           [--trials N] [--out DIR]     grasp the clicked point in new scenes\n"
               "           [--distractors A,B] [--absent-trials N] [--finger-pad-mm W,L]\n"
               "           [--axis-directions N] [--contact-depths-mm 10,0]\n"
               "           [--reference-keypoint NAME --trial-objects A,B]\n");
}

}  // namespace

int main(int argc, char** argv) {
  // Every command that runs the network (train, evaluate, scatter, grasp) reuses freed memory.
  don::common::UseCachingMallocPolicy();
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) {
    PrintUsage();
    return argc < 2 ? 2 : 0;
  }
  const std::string command = argv[1];
  if (command == "objects") return don::tools::RunObjects(argc, argv);
  if (command == "collect") return don::tools::RunCollect(argc, argv);
  if (command == "process") return don::tools::RunProcess(argc, argv);
  if (command == "train") return don::tools::RunTrain(argc, argv);
  if (command == "grasp") return don::tools::RunGrasp(argc, argv);
  if (command == "evaluate") return don::tools::RunEvaluate(argc, argv);
  if (command == "scatter") return don::tools::RunScatter(argc, argv);
  if (command == "keypoints") return don::tools::RunKeypoints(argc, argv);
  std::fprintf(stderr, "don: unknown command '%s'\n", command.c_str());
  PrintUsage();
  return 2;
}

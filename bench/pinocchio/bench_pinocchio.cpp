// Pinocchio's side of bench-dynamics (bench/src/dynamics.rs): the same calls
// on the same states, timed the same way, driven over stdin so that the Rust
// binary can interleave the two implementations pair by pair. Built by
// scripts/pinocchio-bench.sh (g++ -O3 against the pin wheel's
// libpinocchio_default). Only timing happens here; percentiles and ratios are
// computed in Rust.
//
// Protocol, one command per line:
//   arm NAME URDF NV NSTATES      then NSTATES lines of 4*NV numbers: q qd qdd tau
//   run NAME ALGO SAMPLES BATCH   -> "ok" then SAMPLES ns-per-call values
//                                    (each the mean of BATCH consecutive calls)
//   quit
#include <chrono>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/regressor.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/parsers/urdf.hpp>

namespace pin = pinocchio;

struct Arm {
  pin::Model model;
  pin::Data data;
  std::vector<Eigen::VectorXd> q, qd, qdd, tau;
};

static double run(Arm &a, const std::string &algo, std::size_t &k, std::size_t batch) {
  const std::size_t n = a.q.size();
  auto t0 = std::chrono::steady_clock::now();
  if (algo == "rnea") {
    for (std::size_t b = 0; b < batch; ++b, ++k)
      pin::rnea(a.model, a.data, a.q[k % n], a.qd[k % n], a.qdd[k % n]);
  } else if (algo == "crba") {
    for (std::size_t b = 0; b < batch; ++b, ++k) pin::crba(a.model, a.data, a.q[k % n]);
  } else if (algo == "aba") {
    for (std::size_t b = 0; b < batch; ++b, ++k)
      pin::aba(a.model, a.data, a.q[k % n], a.qd[k % n], a.tau[k % n]);
  } else if (algo == "regressor") {
    for (std::size_t b = 0; b < batch; ++b, ++k)
      pin::computeJointTorqueRegressor(a.model, a.data, a.q[k % n], a.qd[k % n], a.qdd[k % n]);
  } else {
    return -1.0;
  }
  auto t1 = std::chrono::steady_clock::now();
  return std::chrono::duration<double, std::nano>(t1 - t0).count() / double(batch);
}

int main() {
  std::ios::sync_with_stdio(false);
  std::map<std::string, Arm> arms;
  std::string line;
  while (std::getline(std::cin, line)) {
    std::istringstream in(line);
    std::string cmd;
    in >> cmd;
    if (cmd == "quit") return 0;
    if (cmd == "arm") {
      std::string name, urdf;
      int nv = 0, ns = 0;
      in >> name >> urdf >> nv >> ns;
      Arm a;
      try {
        pin::urdf::buildModel(urdf, a.model);
      } catch (const std::exception &e) {
        std::cout << "error " << e.what() << std::endl;
        continue;
      }
      if (a.model.nv != nv) {
        std::cout << "error " << urdf << ": nv " << a.model.nv << " != " << nv << std::endl;
        continue;
      }
      a.data = pin::Data(a.model);
      for (int s = 0; s < ns; ++s) {
        std::getline(std::cin, line);
        std::istringstream st(line);
        Eigen::VectorXd v[4];
        for (auto &x : v) {
          x.resize(nv);
          for (int i = 0; i < nv; ++i) st >> x[i];
        }
        a.q.push_back(v[0]);
        a.qd.push_back(v[1]);
        a.qdd.push_back(v[2]);
        a.tau.push_back(v[3]);
      }
      arms[name] = std::move(a);
      std::cout << "ok" << std::endl;
    } else if (cmd == "run") {
      std::string name, algo;
      std::size_t samples = 0, batch = 1;
      in >> name >> algo >> samples >> batch;
      auto it = arms.find(name);
      if (it == arms.end() || batch == 0) {
        std::cout << "error unknown arm " << name << std::endl;
        continue;
      }
      std::vector<double> out(samples);
      std::size_t k = 0;
      bool bad = false;
      for (auto &o : out) {
        o = run(it->second, algo, k, batch);
        bad = bad || o < 0;
      }
      if (bad) {
        std::cout << "error unknown algorithm " << algo << std::endl;
        continue;
      }
      std::cout << "ok";
      for (double o : out) std::cout << ' ' << o;
      std::cout << std::endl;
    } else {
      std::cout << "error unknown command " << cmd << std::endl;
    }
  }
  return 0;
}

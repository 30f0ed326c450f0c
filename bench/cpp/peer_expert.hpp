// What both expert peers share (pinocchio_peer.cpp, planar; pinocchio_peer3d.cpp, 3-D): the
// small joint collection their algorithms are instantiated over, and the dynamics of one
// controller step as a Pinocchio expert computes them.
//
// Included first (before the Pinocchio headers a peer includes itself): the joint collection
// must be declared before pinocchio/multibody.hpp. Everything here has internal linkage or is a
// template, so each peer's compiler sees and inlines it.
//
// ExpertDynamics on a fixed-base model (the tree welded at the stance foot), in Pinocchio's
// coordinates:
//  * aba (WORLD convention): q''; it leaves the bodies' world velocities v_i, accelerations a_i,
//    momenta h_i and forces, summed over the subtrees F_i, whose root sum plus the foot's own
//    constant share is the ground wrench w (about the world origin);
//  * crba (WORLD): M and the composite inertias acting on the joints' world axes, the columns of
//    crba's Ag before its centroidal shift: dw/dq'' (the wrench is affine in q'');
//  * one O(n) sweep: the rates at q''' = 0 of the torques and of the wrench. In world
//    coordinates, with joint motion S_i, jerk j_i, inertia I_i and force f_i = I_i (a_i - g) + v_i x* h_i:
//      d/dt S_i = v_i x S_i,  j_i = j_p + 2 (v_i x S_i) q''_i + (a_i x S_i + v_i x (v_i x S_i)) q'_i,
//      d/dt (I x) = v x* (I x) - I (v x x), so
//      f'_i = v x* (I (a - g)) - I (v x (a - g)) + I j + a x* h + v x* (v x* h) + v x* (I a);
//    with the subtree sums F'_i: tau'_i = (v_i x S_i) . F_i + S_i . F'_i, and w' = F'_0.
// No heap allocation after init().

#ifndef ZMPGUARD_PEER_EXPERT_HPP
#define ZMPGUARD_PEER_EXPERT_HPP

#include <pinocchio/multibody/joint.hpp>

#include <boost/variant.hpp>

#include <vector>

namespace zmpg {
// The joint collection of the peers: revolute about x, y, z or an arbitrary axis, prismatic
// along x, y, z (the 3-D project peer's base), and the mimic joint Pinocchio's model code refers to.
template <typename _Scalar, int _Options>
struct Joints3d {
  typedef _Scalar Scalar;
  static constexpr int Options = _Options;
  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 0> JointModelRX;
  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 1> JointModelRY;
  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 2> JointModelRZ;
  typedef pinocchio::JointModelRevoluteUnalignedTpl<Scalar, Options> JointModelRevoluteUnaligned;
  typedef pinocchio::JointModelPrismaticTpl<Scalar, Options, 0> JointModelPX;
  typedef pinocchio::JointModelPrismaticTpl<Scalar, Options, 1> JointModelPY;
  typedef pinocchio::JointModelPrismaticTpl<Scalar, Options, 2> JointModelPZ;
  typedef pinocchio::JointModelMimicTpl<Scalar, Options, Joints3d> JointModelMimic;
  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 0> JointDataRX;
  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 1> JointDataRY;
  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 2> JointDataRZ;
  typedef pinocchio::JointDataRevoluteUnalignedTpl<Scalar, Options> JointDataRevoluteUnaligned;
  typedef pinocchio::JointDataPrismaticTpl<Scalar, Options, 0> JointDataPX;
  typedef pinocchio::JointDataPrismaticTpl<Scalar, Options, 1> JointDataPY;
  typedef pinocchio::JointDataPrismaticTpl<Scalar, Options, 2> JointDataPZ;
  typedef pinocchio::JointDataMimicTpl<Scalar, Options, Joints3d> JointDataMimic;
  typedef boost::variant<JointModelRX, JointModelRY, JointModelRZ, JointModelRevoluteUnaligned, JointModelPX,
                         JointModelPY, JointModelPZ, boost::recursive_wrapper<JointModelMimic>> JointModelVariant;
  typedef boost::variant<JointDataRX, JointDataRY, JointDataRZ, JointDataRevoluteUnaligned, JointDataPX,
                         JointDataPY, JointDataPZ, boost::recursive_wrapper<JointDataMimic>> JointDataVariant;
};
}  // namespace zmpg

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>

namespace zmpg {

typedef pinocchio::ModelTpl<double, 0, Joints3d> SmallModel;
typedef pinocchio::DataTpl<double, 0, Joints3d> SmallData;

// One controller step's dynamics on the welded model (see the header's comment). After run():
// ddq (fd.ddq), w and wdot (the ground wrench and its rate at q''' = 0), Gw (dw/dq'', 6 x nv),
// M (symmetric, full), tdot (the torques' rate at q''' = 0), all in Pinocchio's coordinates.
struct ExpertDynamics {
  SmallData fd;
  pinocchio::Force f_root, w, wdot;  // f_root: the welded root body's own (constant) force
  Eigen::MatrixXd Gw, M;
  Eigen::VectorXd tdot;
  std::vector<pinocchio::Motion> jerk, vxS;
  std::vector<pinocchio::Force> Fdot;

  void init(const SmallModel& fm, const pinocchio::Inertia& root) {
    fd = SmallData(fm);
    f_root = root * (-fm.gravity);
    Gw.resize(6, fm.nv); M.resize(fm.nv, fm.nv); tdot.resize(fm.nv);
    jerk.assign(fm.njoints, pinocchio::Motion::Zero());
    vxS.assign(fm.njoints, pinocchio::Motion::Zero());
    Fdot.assign(fm.njoints, pinocchio::Force::Zero());
  }

  template <class Q, class V, class T>
  void run(const SmallModel& fm, const Q& q, const V& qd, const T& tau) {
    namespace pin = pinocchio;
    pin::aba(fm, fd, q, qd, tau, pin::Convention::WORLD);
    w = fd.of[0] + f_root;  // aba's forces, summed over the subtrees
    pin::crba(fm, fd, q, pin::Convention::WORLD);
    M.triangularView<Eigen::StrictlyLower>() = fd.M.transpose();
    M.triangularView<Eigen::Upper>() = fd.M;
    Fdot[0].setZero();
    for (pin::JointIndex i = 1; i < pin::JointIndex(fm.njoints); ++i) {
      const pin::JointIndex p = fm.parents[i];
      const int k = fm.joints[i].idx_v();
      const pin::Motion S(fd.J.col(k));
      const pin::Motion& v = fd.ov[i];
      const pin::Motion& a = fd.oa[i];
      vxS[i] = v.cross(S);
      jerk[i] = (p > 0 ? jerk[p] : pin::Motion::Zero()) + vxS[i] * (2 * fd.ddq[k]) + (a.cross(S) + v.cross(vxS[i])) * qd[k];
      const pin::Inertia& I = fd.oinertias[i];
      const pin::Force& h = fd.oh[i];
      const pin::Motion& ag = fd.oa_gf[i];
      Fdot[i] = v.cross(I * ag) - I * v.cross(ag) + I * jerk[i] + a.cross(h) + v.cross(v.cross(h)) + v.cross(I * a);
    }
    for (pin::JointIndex i = pin::JointIndex(fm.njoints) - 1; i > 0; --i) {
      const int k = fm.joints[i].idx_v();
      const pin::Motion S(fd.J.col(k));
      tdot[k] = vxS[i].dot(fd.of[i]) + S.dot(Fdot[i]);
      Fdot[fm.parents[i]] += Fdot[i];
    }
    wdot = Fdot[0];
    // crba's Ag with its centroidal shift undone: the wrench about the world origin per unit q''
    const Eigen::Vector3d com = fd.com[0];
    for (int k = 0; k < fm.nv; ++k) {
      Gw.col(k).head<3>() = fd.Ag.col(k).head<3>();
      Gw.col(k).tail<3>() = fd.Ag.col(k).tail<3>() - Gw.col(k).head<3>().cross(com);
    }
  }
};

}  // namespace zmpg

#endif  // ZMPGUARD_PEER_EXPERT_HPP

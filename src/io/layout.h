// opmloc/io/layout.h — the `opmloc.layout/1` file (INTERFACES.md): sensors with their
// nominal poses, models, gains and channel names, fixed external sources, and head coils.
//
// Ids are strings in files only. Inside the program an element is named by a typed,
// resolved index: SensorIndex, SourceIndex (a fixed source), HeadCoilIndex, or an
// EmitterRef (any element that can emit). The Layout owns its id index: elements are
// added through add(), which keeps the index right, and ids never change afterwards.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "io/input_error.h"
#include "physics/sensor_model.h"

namespace opmloc {

/// A strongly typed index into one of the layout's element lists.
template <class Tag>
struct TypedIndex {
  int value = -1;
  constexpr TypedIndex() = default;
  constexpr explicit TypedIndex(int v) : value(v) {}
  constexpr bool valid() const { return value >= 0; }
  friend constexpr bool operator==(TypedIndex a, TypedIndex b) { return a.value == b.value; }
  friend constexpr bool operator<(TypedIndex a, TypedIndex b) { return a.value < b.value; }
};
using SensorIndex = TypedIndex<struct SensorTag>;
using SourceIndex = TypedIndex<struct FixedSourceTag>;
using HeadCoilIndex = TypedIndex<struct HeadCoilTag>;

enum class ElementKind : unsigned char { kSensor, kFixedSource, kHeadCoil };

/// Any element that can emit: a sensor, a fixed source or a head coil.
struct EmitterRef {
  ElementKind kind = ElementKind::kSensor;
  int index = -1;
  static EmitterRef of(SensorIndex s) { return {ElementKind::kSensor, s.value}; }
  static EmitterRef of(SourceIndex s) { return {ElementKind::kFixedSource, s.value}; }
  static EmitterRef of(HeadCoilIndex h) { return {ElementKind::kHeadCoil, h.value}; }
  bool is_sensor() const { return kind == ElementKind::kSensor; }
  bool is_fixed() const { return kind == ElementKind::kFixedSource; }
  bool is_head_coil() const { return kind == ElementKind::kHeadCoil; }
  SensorIndex sensor() const { return SensorIndex(is_sensor() ? index : -1); }
  HeadCoilIndex head_coil() const { return HeadCoilIndex(is_head_coil() ? index : -1); }
  friend bool operator==(EmitterRef a, EmitterRef b) { return a.kind == b.kind && a.index == b.index; }
  friend bool operator<(EmitterRef a, EmitterRef b) {
    return a.kind != b.kind ? a.kind < b.kind : a.index < b.index;
  }
};

/// Anatomical label of a head coil (Neuromag head frame).
enum class Fiducial { kNone, kNasion, kLpa, kRpa };

/// One element of the array. For a head coil, `pose.position` is the rough guess and
/// `pose.R` is identity: its single coil's axis is given in the layout frame.
struct Element {
  std::string id;
  ElementKind kind = ElementKind::kSensor;
  Pose pose;                          ///< nominal pose in the layout frame
  SensorModel model;                  ///< fixed sources and head coils: coils only
  std::vector<double> gains;          ///< one per measure axis (1 by default)
  std::vector<std::string> channels;  ///< recording channel name per measure axis (optional)
  Fiducial label = Fiducial::kNone;   ///< head coils only
  bool has_own_model = false;         ///< written with its own "model" key
  bool is_sensor() const { return kind == ElementKind::kSensor; }
};

class Layout {
 public:
  std::string frame = "helmet";
  SensorModel default_model;

  const std::vector<Element>& sensors() const { return sensors_; }
  const std::vector<Element>& sources() const { return sources_; }
  const std::vector<Element>& head_coils() const { return head_coils_; }
  int num_sensors() const { return static_cast<int>(sensors_.size()); }
  int num_sources() const { return static_cast<int>(sources_.size()); }
  int num_head_coils() const { return static_cast<int>(head_coils_.size()); }

  const Element& sensor(SensorIndex i) const { return sensors_[i.value]; }
  const Element& source(SourceIndex i) const { return sources_[i.value]; }
  const Element& head_coil(HeadCoilIndex i) const { return head_coils_[i.value]; }
  const Element& element(EmitterRef r) const;

  /// Resolves an id (parsers and writers only). nullopt when unknown.
  std::optional<EmitterRef> find(const std::string& id) const;
  /// Resolves an id or throws InputError "unknown id \"...\"".
  EmitterRef ref(const std::string& id) const;
  /// The sensor of that id, or throws InputError naming `what` (e.g. "reference").
  SensorIndex sensor_index(const std::string& id, const std::string& what) const;
  bool contains(const std::string& id) const { return index_.count(id) > 0; }

  /// Appends an element to the list of its kind; throws InputError on a duplicate or
  /// empty id.
  EmitterRef add(Element e);

  /// Mutable access to everything but the id (which the index depends on).
  void set_pose(EmitterRef r, const Pose& p) { mutable_element(r).pose = p; }
  SensorModel& model_mut(EmitterRef r) { return mutable_element(r).model; }
  std::vector<double>& gains_mut(SensorIndex s) { return sensors_[s.value].gains; }
  void set_channels(SensorIndex s, std::vector<std::string> names) {
    sensors_[s.value].channels = std::move(names);
  }
  void set_label(HeadCoilIndex h, Fiducial f) { head_coils_[h.value].label = f; }
  void clear_sources();
  void clear_head_coils();

  /// Recording channel name of a sensor's measure axis (the layout's `channels`, or
  /// "<id>-X|Y|Z|A<k>" when none are given).
  std::string channel_name(SensorIndex s, int axis) const;

 private:
  Element& mutable_element(EmitterRef r);
  void reindex();
  std::vector<Element> sensors_, sources_, head_coils_;
  std::map<std::string, EmitterRef> index_;
};

/// "X", "Y", "Z" for an axis along the frame's x, y, z, else "A<k+1>".
std::string axis_label(const Vec3d& axis, int k);

const char* to_string(Fiducial f);

}  // namespace opmloc

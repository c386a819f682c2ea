// opmloc/io/layout.cpp — the layout's domain model: elements by id and kind, channel
// names. Its JSON form (parse, write, unknown keys) is io/layout_json.cpp.
#include "io/layout.h"

#include <string>

namespace opmloc {

const char* to_string(Fiducial f) {
  switch (f) {
    case Fiducial::kNasion: return "nasion";
    case Fiducial::kLpa: return "lpa";
    case Fiducial::kRpa: return "rpa";
    case Fiducial::kNone: return "";
  }
  return "";
}

std::string axis_label(const Vec3d& a, int k) {
  const char* names[3] = {"X", "Y", "Z"};
  for (int i = 0; i < 3; ++i)
    if ((a - Vec3d::Unit(i)).norm() < 1e-9) return names[i];
  std::string label = "A";  // (not "A" + to_string: GCC 12 warns falsely, -Wrestrict)
  label += std::to_string(k + 1);
  return label;
}

const Element& Layout::element(EmitterRef r) const {
  switch (r.kind) {
    case ElementKind::kSensor: return sensors_[r.index];
    case ElementKind::kFixedSource: return sources_[r.index];
    case ElementKind::kHeadCoil: return head_coils_[r.index];
  }
  return sensors_[r.index];
}

Element& Layout::mutable_element(EmitterRef r) {
  return const_cast<Element&>(static_cast<const Layout*>(this)->element(r));
}

std::optional<EmitterRef> Layout::find(const std::string& id) const {
  auto it = index_.find(id);
  if (it == index_.end()) return std::nullopt;
  return it->second;
}

EmitterRef Layout::ref(const std::string& id) const {
  auto it = index_.find(id);
  if (it == index_.end()) throw InputError("unknown id \"" + id + "\"");
  return it->second;
}

SensorIndex Layout::sensor_index(const std::string& id, const std::string& what) const {
  const auto r = find(id);
  if (!r) throw InputError(what + ": unknown sensor id \"" + id + "\"");
  if (!r->is_sensor()) throw InputError(what + ": \"" + id + "\" is not a sensor");
  return r->sensor();
}

EmitterRef Layout::add(Element e) {
  if (e.id.empty()) throw InputError("layout: empty id");
  if (index_.count(e.id)) throw InputError("layout: duplicate id \"" + e.id + "\"");
  std::vector<Element>* list = e.kind == ElementKind::kSensor        ? &sensors_
                               : e.kind == ElementKind::kFixedSource ? &sources_
                                                                     : &head_coils_;
  const EmitterRef r{e.kind, static_cast<int>(list->size())};
  index_[e.id] = r;
  list->push_back(std::move(e));
  return r;
}

void Layout::clear_sources() {
  sources_.clear();
  reindex();
}

void Layout::clear_head_coils() {
  head_coils_.clear();
  reindex();
}

void Layout::reindex() {
  index_.clear();
  for (const auto* list : {&sensors_, &sources_, &head_coils_})
    for (size_t i = 0; i < list->size(); ++i)
      index_[(*list)[i].id] = EmitterRef{(*list)[i].kind, static_cast<int>(i)};
}

std::string Layout::channel_name(SensorIndex s, int axis) const {
  const Element& e = sensors_[s.value];
  if (axis < static_cast<int>(e.channels.size())) return e.channels[axis];
  return e.id + "-" + axis_label(e.model.measure_axes[axis], axis);
}

}  // namespace opmloc

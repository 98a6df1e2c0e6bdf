#include "hilbench/bench/report.hpp"

#include "hilbench/bench/report_page.hpp"

#include <vtkActor.h>
#include <vtkAxis.h>
#include <vtkCamera.h>
#include <vtkCellArray.h>
#include <vtkChartLegend.h>
#include <vtkChartXY.h>
#include <vtkContextScene.h>
#include <vtkContextView.h>
#include <vtkCubeAxesActor.h>
#include <vtkFloatArray.h>
#include <vtkNew.h>
#include <vtkPNGWriter.h>
#include <vtkPen.h>
#include <vtkPlot.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkPolyDataMapper.h>
#include <vtkProperty.h>
#include <vtkRenderWindow.h>
#include <vtkRenderer.h>
#include <vtkTable.h>
#include <vtkTextActor.h>
#include <vtkTextProperty.h>
#include <vtkWindowToImageFilter.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "hilbench/analysis/calibration.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/csv.hpp"

namespace hilbench::bench {

namespace fs = std::filesystem;

namespace {

constexpr const char* kFont =
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";  // brackets render right
constexpr int kWidth = 1200, kHeight = 900;

struct Series {
  std::string name;
  std::vector<double> x, y;
  unsigned char r, g, b;
  bool points = true;
};

void font(vtkTextProperty* p, int size) {
  p->SetFontFamily(VTK_FONT_FILE);
  p->SetFontFile(kFont);
  p->SetFontSize(size);
}

// One 2D chart to a PNG; `equal` keeps the axes' scales equal (point clouds).
void chart_png(const fs::path& png, const std::string& title, const std::string& xlabel,
               const std::string& ylabel, const std::vector<Series>& series, bool equal) {
  vtkNew<vtkContextView> view;
  view->GetRenderWindow()->SetOffScreenRendering(1);
  view->GetRenderWindow()->SetSize(kWidth, kHeight);
  view->GetRenderer()->SetBackground(1, 1, 1);
  vtkNew<vtkChartXY> chart;
  view->GetScene()->AddItem(chart);
  chart->SetTitle(title);
  font(chart->GetTitleProperties(), 26);
  chart->SetShowLegend(true);
  font(chart->GetLegend()->GetLabelProperties(), 20);
  double lo = 1e300, hi = -1e300;
  for (const auto& s : series) {
    vtkNew<vtkTable> t;
    vtkNew<vtkFloatArray> ax, ay;
    ax->SetName((s.name + " x").c_str());
    ay->SetName(s.name.c_str());
    t->AddColumn(ax);
    t->AddColumn(ay);
    // Thin long series: a chart shows at most ~20k points.
    const size_t stride = std::max<size_t>(1, s.x.size() / 20000);
    t->SetNumberOfRows(static_cast<vtkIdType>((s.x.size() + stride - 1) / stride));
    vtkIdType row = 0;
    for (size_t i = 0; i < s.x.size(); i += stride, ++row) {
      t->SetValue(row, 0, s.x[i]);
      t->SetValue(row, 1, s.y[i]);
      if (std::isfinite(s.x[i]) && std::isfinite(s.y[i]))
        lo = std::min({lo, s.x[i], s.y[i]}), hi = std::max({hi, s.x[i], s.y[i]});
    }
    vtkPlot* p = chart->AddPlot(s.points ? vtkChart::POINTS : vtkChart::LINE);
    p->SetInputData(t, 0, 1);
    p->SetColor(s.r, s.g, s.b, 255);
    p->SetWidth(s.points ? 1.5f : 2.0f);
    p->SetLabel(s.name);
  }
  for (int a : {vtkAxis::BOTTOM, vtkAxis::LEFT}) {
    vtkAxis* axis = chart->GetAxis(a);
    axis->SetTitle(a == vtkAxis::BOTTOM ? xlabel : ylabel);
    font(axis->GetTitleProperties(), 22);
    font(axis->GetLabelProperties(), 18);
    if (equal && hi > lo) {
      const double pad = 0.05 * (hi - lo);
      axis->SetBehavior(vtkAxis::FIXED);
      axis->SetRange(lo - pad, hi + pad);
    }
  }
  view->GetRenderWindow()->Render();
  vtkNew<vtkWindowToImageFilter> grab;
  grab->SetInput(view->GetRenderWindow());
  grab->Update();
  vtkNew<vtkPNGWriter> w;
  w->SetFileName(png.string().c_str());
  w->SetInputConnection(grab->GetOutputPort());
  w->Write();
}

// Raw and calibrated samples as 3D point clouds, with scaled axes, seen obliquely.
void cloud3d_png(const fs::path& png, const std::vector<Eigen::Vector3d>& raw,
                 const std::vector<Eigen::Vector3d>& cal, const std::string& title) {
  vtkNew<vtkRenderer> ren;
  ren->SetBackground(1, 1, 1);
  double bounds[6] = {1e300, -1e300, 1e300, -1e300, 1e300, -1e300};
  auto cloud = [&](const std::vector<Eigen::Vector3d>& pts, double r, double g, double b) {
    vtkNew<vtkPoints> points;
    vtkNew<vtkCellArray> verts;
    const size_t stride = std::max<size_t>(1, pts.size() / 20000);
    for (size_t i = 0; i < pts.size(); i += stride) {
      const vtkIdType id = points->InsertNextPoint(pts[i].x(), pts[i].y(), pts[i].z());
      verts->InsertNextCell(1, &id);
      for (int k = 0; k < 3; ++k)
        bounds[2 * k] = std::min(bounds[2 * k], pts[i](k)),
                   bounds[2 * k + 1] = std::max(bounds[2 * k + 1], pts[i](k));
    }
    vtkNew<vtkPolyData> poly;
    poly->SetPoints(points);
    poly->SetVerts(verts);
    vtkNew<vtkPolyDataMapper> mapper;
    mapper->SetInputData(poly);
    vtkNew<vtkActor> actor;
    actor->SetMapper(mapper);
    actor->GetProperty()->SetColor(r, g, b);
    actor->GetProperty()->SetPointSize(2.5f);
    ren->AddActor(actor);
  };
  cloud(raw, 0.78, 0.24, 0.16);
  cloud(cal, 0.12, 0.35, 0.78);
  vtkNew<vtkCubeAxesActor> axes;
  axes->SetBounds(bounds);
  axes->SetCamera(ren->GetActiveCamera());
  axes->SetXTitle("x (gauss)");
  axes->SetYTitle("y (gauss)");
  axes->SetZTitle("z (gauss)");
  axes->SetFlyModeToOuterEdges();
  axes->SetXAxisMinorTickVisibility(0), axes->SetYAxisMinorTickVisibility(0),
      axes->SetZAxisMinorTickVisibility(0);
  for (int i = 0; i < 3; ++i) {
    axes->GetTitleTextProperty(i)->SetColor(0.1, 0.1, 0.1);
    font(axes->GetTitleTextProperty(i), 22);
    axes->GetLabelTextProperty(i)->SetColor(0.2, 0.2, 0.2);
    font(axes->GetLabelTextProperty(i), 16);
  }
  axes->GetXAxesLinesProperty()->SetColor(0.3, 0.3, 0.3);
  axes->GetYAxesLinesProperty()->SetColor(0.3, 0.3, 0.3);
  axes->GetZAxesLinesProperty()->SetColor(0.3, 0.3, 0.3);
  ren->AddActor(axes);
  vtkNew<vtkTextActor> caption;
  caption->SetInput((title + "   red: raw   blue: calibrated").c_str());
  font(caption->GetTextProperty(), 24);
  caption->GetTextProperty()->SetColor(0.1, 0.1, 0.1);
  caption->SetDisplayPosition(20, kHeight - 40);
  ren->AddActor2D(caption);
  ren->ResetCamera();
  ren->GetActiveCamera()->Azimuth(35);
  ren->GetActiveCamera()->Elevation(25);
  ren->GetActiveCamera()->Zoom(0.85);
  vtkNew<vtkRenderWindow> win;
  win->SetOffScreenRendering(1);
  win->SetSize(kWidth, kHeight);
  win->AddRenderer(ren);
  win->Render();
  vtkNew<vtkWindowToImageFilter> grab;
  grab->SetInput(win);
  grab->Update();
  vtkNew<vtkPNGWriter> w;
  w->SetFileName(png.string().c_str());
  w->SetInputConnection(grab->GetOutputPort());
  w->Write();
}

}  // namespace

// Several units: a report per unit in its folder, and a page with a line per unit.
static std::vector<std::string> write_units_report(const fs::path& dir, const nlohmann::json& man,
                                                   const nlohmann::json& res) {
  std::vector<std::string> pngs;
  for (const auto& u : man["units"]) {
    const std::string rel = u.value("dir", "");
    if (rel.empty() || !fs::exists(dir / rel / "results.json")) continue;
    for (const auto& p : write_report((dir / rel).string())) pngs.push_back(rel + "/" + p);
  }
  write_units_page(dir, man, res);
  return pngs;
}

std::vector<std::string> write_report(const std::string& run_dir_s) {
  const fs::path dir(run_dir_s);
  // A unit of a several-unit run (RUN/units/SERIAL): the run's manifest and table are two up.
  const bool unit_dir =
      !fs::exists(dir / "manifest.json") && dir.parent_path().filename() == "units";
  const fs::path root = unit_dir ? dir.parent_path().parent_path() : dir;
  auto man = load_json_file((root / "manifest.json").string());
  const auto res = load_json_file((dir / "results.json").string());
  if (unit_dir) man["unit"] = dir.filename().string();
  if (!unit_dir && man.contains("units") && man["units"].size() > 1)
    return write_units_report(dir, man, res);
  std::vector<std::string> pngs;
  std::string why_no_plots;
  const char* display = std::getenv("DISPLAY");
  if (!display || !*display) {
    why_no_plots =
        "no X display: VTK renders through GLX only; run under xvfb-run (./hilbench does)";
  } else if (fs::exists(dir / "mag.csv") && fs::exists(dir / "calibration.json") &&
             fs::exists(dir / "filtered.csv")) {
    const auto mag = core::read_csv((dir / "mag.csv").string());
    const auto cal =
        analysis::calibration_from_json(load_json_file((dir / "calibration.json").string()));
    const auto mx = mag.values("x_gauss"), my = mag.values("y_gauss"), mz = mag.values("z_gauss");
    Series raw_xy{"raw", mx, my, 200, 60, 40}, raw_yz{"raw", my, mz, 200, 60, 40};
    Series cal_xy{"calibrated", {}, {}, 30, 90, 200}, cal_yz{"calibrated", {}, {}, 30, 90, 200};
    for (size_t i = 0; i < mx.size(); ++i) {
      const Eigen::Vector3d c = cal.apply(Eigen::Vector3d(mx[i], my[i], mz[i]));
      cal_xy.x.push_back(c.x()), cal_xy.y.push_back(c.y()), cal_yz.x.push_back(c.y()),
          cal_yz.y.push_back(c.z());
    }
    {
      std::vector<Eigen::Vector3d> raw3, cal3;
      for (size_t i = 0; i < mx.size(); ++i) {
        raw3.emplace_back(mx[i], my[i], mz[i]);
        cal3.push_back(cal.apply(raw3.back()));
      }
      cloud3d_png(dir / "cloud_3d.png", raw3, cal3,
                  "Magnetometer samples in 3D (method: " + cal.method + ")");
    }
    chart_png(dir / "cloud_xy.png", "Magnetometer samples, x-y plane (method: " + cal.method + ")",
              "x (gauss)", "y (gauss)", {raw_xy, cal_xy}, true);
    chart_png(dir / "cloud_yz.png", "Magnetometer samples, y-z plane", "y (gauss)", "z (gauss)",
              {raw_yz, cal_yz}, true);
    const auto f = core::read_csv((dir / "filtered.csv").string());
    const auto t = f.values("t_s");
    Series meas{"calibrated (input)", t, f.values("y_cal"), 150, 150, 150};
    Series filt{"filtered (current model)", t, f.values("y_filtered"), 30, 90, 200, false};
    Series expd{"expected from table truth", t, f.values("y_expected"), 20, 160, 60, false};
    chart_png(dir / "filter_y.png", "Filter on the y axis (the spin shows here): before and after",
              "t (s)", "y (gauss)", {meas, expd, filt}, false);
    Series err_raw{"calibrated - expected", t, {}, 150, 150, 150},
        err_f{"filtered - expected", t, {}, 30, 90, 200, false};
    const auto xc = f.values("y_cal"), xf = f.values("y_filtered"), xe = f.values("y_expected");
    for (size_t i = 0; i < t.size(); ++i)
      err_raw.y.push_back(xc[i] - xe[i]), err_f.y.push_back(xf[i] - xe[i]);
    chart_png(dir / "filter_y_error.png", "Filter error on the y axis", "t (s)", "error (gauss)",
              {err_raw, err_f}, false);
    if (fs::exists(root / "table.csv")) {
      const auto tab = core::read_csv((root / "table.csv").string());
      const auto tt = tab.values("t_s");
      chart_png(dir / "table.png", "Turntable: commanded target and actual angle", "t (s)",
                "angle (deg)",
                {{"roll actual", tt, tab.values("roll_deg"), 200, 60, 40, false},
                 {"roll target", tt, tab.values("roll_target_deg"), 240, 170, 150, false},
                 {"pitch actual", tt, tab.values("pitch_deg"), 30, 90, 200, false},
                 {"pitch target", tt, tab.values("pitch_target_deg"), 150, 180, 240, false},
                 {"yaw actual", tt, tab.values("yaw_deg"), 20, 140, 60, false},
                 {"yaw target", tt, tab.values("yaw_target_deg"), 150, 220, 160, false}},
                false);
      pngs.push_back("table.png");
    }
    pngs.insert(pngs.begin(), {"cloud_3d.png", "cloud_xy.png", "cloud_yz.png", "filter_y.png",
                               "filter_y_error.png"});
  } else {
    why_no_plots = "the run ended before its analysis: nothing to plot";
  }

  write_report_page(dir, man, res, pngs, why_no_plots);
  return pngs;
}

}  // namespace hilbench::bench

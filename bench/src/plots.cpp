// The report's plots, rendered offscreen by VTK: built as libhilbench_plots.so and loaded by
// report.cpp only when a report is drawn (no other command loads VTK).
#include "hilbench/bench/profile.hpp"
#include "hilbench/bench/report_page.hpp"

#include <png.h>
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
#include <vtkImageData.h>
#include <vtkMatrix4x4.h>
#include <vtkNew.h>
#include <vtkPen.h>
#include <vtkPlot.h>
#include <vtkPlotPoints.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkPolyDataMapper.h>
#include <vtkProperty.h>
#include <vtkRenderWindow.h>
#include <vtkRenderer.h>
#include <vtkSphereSource.h>
#include <vtkTable.h>
#include <vtkTextActor.h>
#include <vtkTextProperty.h>
#include <vtkTransform.h>
#include <vtkTransformPolyDataFilter.h>
#include <vtkWindowToImageFilter.h>

#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <new>
#include <nlohmann/json.hpp>
#include <optional>
#include <thread>

#include "hilbench/analysis/calibration.hpp"
#include "hilbench/app/csv.hpp"
#include "hilbench/bench/runfiles.hpp"
#include "hilbench/core/error.hpp"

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
  int marker = 0;  // vtkPlotPoints marker style (0: the default)
  float size = 0;  // marker size or line width (0: the default)
};

std::string num_text(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.4g", v);
  return b;
}

void font(vtkTextProperty* p, int size) {
  p->SetFontFamily(VTK_FONT_FILE);
  p->SetFontFile(kFont);
  p->SetFontSize(size);
}

// The plots a process draws share one view: its window and GL context are made once (Mesa's
// software renderer: 0.3 s, and 0.2 s more for the first chart's shaders and fonts). Set while
// they are drawn. No multisampling: on Mesa's software rasteriser 8x MSAA was 40 % of the report's
// time (acceptance run: 16 plots in 1.9 s instead of 4.2 s; lines are 2 px wide and stay legible).
vtkContextView* g_view = nullptr;

struct ChartView {
  vtkNew<vtkContextView> view;
  ChartView() {
    view->GetRenderWindow()->SetOffScreenRendering(1);
    view->GetRenderWindow()->SetMultiSamples(0);
    view->GetRenderWindow()->SetSize(kWidth, kHeight);
    view->GetRenderer()->SetBackground(1, 1, 1);
    g_view = view;
  }
  ~ChartView() { g_view = nullptr; }
  ChartView(const ChartView&) = delete;
  ChartView& operator=(const ChartView&) = delete;
};

// The window's picture as a PNG, written with libpng directly: vtkPNGWriter tries all five row
// filters at zlib level 5, a third of a chart's time here; the "up" filter at level 2 suits flat
// chart backgrounds (acceptance run: 16 plots 1.02 -> 1.29 MB, 25 ms less each).
void write_png(const fs::path& png, vtkRenderWindow* win) {
  vtkNew<vtkWindowToImageFilter> grab;
  grab->SetInput(win);
  grab->ShouldRerenderOff();  // the caller has just rendered it: by default it renders it again
  grab->Update();
  vtkImageData* img = grab->GetOutput();
  int dims[3];
  img->GetDimensions(dims);
  const int comps = img->GetNumberOfScalarComponents();
  if (img->GetScalarType() != VTK_UNSIGNED_CHAR || (comps != 3 && comps != 4))
    throw Error(png.string() + ": the window's picture is not 8-bit RGB");
  const auto* px = static_cast<const unsigned char*>(img->GetScalarPointer());
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(png.string().c_str(), "wb"),
                                                    &std::fclose);
  if (!f) throw Error(png.string() + ": cannot write: " + std::strerror(errno));
  png_structp w = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = w ? png_create_info_struct(w) : nullptr;
  struct Done {
    png_structp& w;
    png_infop& info;
    ~Done() { png_destroy_write_struct(&w, &info); }
  } done{w, info};
  if (!info) throw Error(png.string() + ": libpng could not start");
  if (setjmp(png_jmpbuf(w))) throw Error(png.string() + ": libpng failed to write it");
  png_init_io(w, f.get());
  png_set_IHDR(w, info, static_cast<png_uint_32>(dims[0]), static_cast<png_uint_32>(dims[1]), 8,
               comps == 4 ? PNG_COLOR_TYPE_RGBA : PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_filter(w, PNG_FILTER_TYPE_BASE, PNG_FILTER_UP);
  png_set_compression_level(w, 2);
  png_write_info(w, info);
  const size_t stride = static_cast<size_t>(dims[0]) * static_cast<size_t>(comps);
  for (int y = dims[1] - 1; y >= 0; --y)  // VTK's rows run bottom up, a PNG's top down
    png_write_row(w, px + stride * static_cast<size_t>(y));
  png_write_end(w, nullptr);
  if (std::fflush(f.get()) != 0 || std::ferror(f.get()))
    throw Error(png.string() + ": cannot write: " + std::strerror(errno));
}

// One 2D chart to a PNG (none when `png` is empty); `equal` keeps the axes' scales equal (point
// clouds). `x_range`: only the samples within it, none thinned (a zoomed window).
void draw_chart_png(const fs::path& png, const std::string& title, const std::string& xlabel,
                    const std::string& ylabel, const std::vector<Series>& series, bool equal,
                    std::optional<std::pair<double, double>> y_range,
                    std::optional<std::pair<double, double>> x_range) {
  vtkContextView* view = g_view;  // the process's (ChartView)
  view->GetScene()->ClearItems();
  vtkNew<vtkChartXY> chart;
  view->GetScene()->AddItem(chart);
  chart->SetTitle(title);
  font(chart->GetTitleProperties(), 26);
  chart->SetShowLegend(true);
  font(chart->GetLegend()->GetLabelProperties(), 20);
  // Above the plot area, not on it: a legend inside covers the data it names.
  chart->GetLegend()->SetInline(false);
  chart->GetLegend()->SetHorizontalAlignment(vtkChartLegend::CENTER);
  chart->GetLegend()->SetVerticalAlignment(vtkChartLegend::TOP);
  double lo = 1e300, hi = -1e300, xlo = 1e300, xhi = -1e300, ylo = 1e300, yhi = -1e300;
  for (const auto& s : series) {
    vtkNew<vtkTable> t;
    vtkNew<vtkFloatArray> ax, ay;
    ax->SetName((s.name + " x").c_str());
    ay->SetName(s.name.c_str());
    t->AddColumn(ax);
    t->AddColumn(ay);
    // Thin long series: a chart shows at most ~20k points.
    size_t first = 0, last = s.x.size();
    if (x_range) {
      first = static_cast<size_t>(std::lower_bound(s.x.begin(), s.x.end(), x_range->first) -
                                  s.x.begin());
      last = static_cast<size_t>(std::upper_bound(s.x.begin(), s.x.end(), x_range->second) -
                                 s.x.begin());
      last = std::max(first, last);
    }
    const size_t stride = std::max<size_t>(1, (last - first) / 20000);
    t->SetNumberOfRows(static_cast<vtkIdType>((last - first + stride - 1) / stride));
    vtkIdType row = 0;
    for (size_t i = first; i < last; i += stride, ++row) {
      t->SetValue(row, 0, s.x[i]);
      t->SetValue(row, 1, s.y[i]);
      if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) {
        lo = std::min({lo, s.x[i], s.y[i]}), hi = std::max({hi, s.x[i], s.y[i]});
        xlo = std::min(xlo, s.x[i]), xhi = std::max(xhi, s.x[i]);
        ylo = std::min(ylo, s.y[i]), yhi = std::max(yhi, s.y[i]);
      }
    }
    vtkPlot* p = chart->AddPlot(s.points ? vtkChart::POINTS : vtkChart::LINE);
    p->SetInputData(t, 0, 1);
    p->SetColor(s.r, s.g, s.b, 255);
    p->SetWidth(s.size > 0 && !s.points ? s.size : s.points ? 1.5f : 2.0f);
    if (auto* pts = vtkPlotPoints::SafeDownCast(p); pts && s.points) {
      if (s.marker) pts->SetMarkerStyle(s.marker);
      if (s.size > 0) pts->SetMarkerSize(s.size);
    }
    p->SetLabel(s.name);
  }
  for (int a : {vtkAxis::BOTTOM, vtkAxis::LEFT}) {
    vtkAxis* axis = chart->GetAxis(a);
    axis->SetTitle(a == vtkAxis::BOTTOM ? xlabel : ylabel);
    font(axis->GetTitleProperties(), 22);
    font(axis->GetLabelProperties(), 18);
  }
  if (y_range) {
    vtkAxis* ly = chart->GetAxis(vtkAxis::LEFT);
    ly->SetBehavior(vtkAxis::FIXED);
    ly->SetRange(y_range->first, y_range->second);
  }
  if (equal && hi > lo) {
    // Equal scales: one gauss is as long across as up. The plot area is known only once drawn:
    // draw, measure the axes in pixels, and give each the range that makes the scales match.
    view->GetRenderWindow()->Render();
    vtkAxis* bx = chart->GetAxis(vtkAxis::BOTTOM);
    vtkAxis* ly = chart->GetAxis(vtkAxis::LEFT);
    const double w_px = std::max(1.0f, bx->GetPoint2()[0] - bx->GetPoint1()[0]);
    const double h_px = std::max(1.0f, ly->GetPoint2()[1] - ly->GetPoint1()[1]);
    const double cx = 0.5 * (xlo + xhi), cy = 0.5 * (ylo + yhi);
    const double per_px = 1.1 * std::max((xhi - xlo) / w_px, (yhi - ylo) / h_px);
    bx->SetBehavior(vtkAxis::FIXED);
    bx->SetRange(cx - per_px * w_px / 2, cx + per_px * w_px / 2);
    ly->SetBehavior(vtkAxis::FIXED);
    ly->SetRange(cy - per_px * h_px / 2, cy + per_px * h_px / 2);
  }
  view->GetRenderWindow()->Render();
  if (!png.empty()) write_png(png, view->GetRenderWindow());
}

// Raw and calibrated samples as 3D point clouds, with scaled axes, seen obliquely.
void draw_cloud3d_png(const fs::path& png, const std::vector<Eigen::Vector3d>& raw,
                      const std::vector<Eigen::Vector3d>& cal, double field,
                      const std::string& title, const Eigen::Matrix3d& S,
                      const Eigen::Vector3d& offset) {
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
  // A wire sphere of the field's radius through the affine map x -> S x + offset (identity and
  // zero: the sphere itself), in the colour (r, g, b) at 35 % on white. Opaque in that colour: a
  // translucent actor makes VTK run its order-independent translucency pass (full-window float
  // buffers, ~0.1 s on Mesa's software renderer) for these thin wires.
  auto wire = [&](const Eigen::Matrix3d& map, const Eigen::Vector3d& shift, double r, double g,
                  double b) {
    vtkNew<vtkSphereSource> sphere;
    sphere->SetRadius(field);
    sphere->SetThetaResolution(24);
    sphere->SetPhiResolution(12);
    vtkNew<vtkMatrix4x4> affine;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) affine->SetElement(i, j, map(i, j));
      affine->SetElement(i, 3, shift(i));
    }
    vtkNew<vtkTransform> xf;
    xf->SetMatrix(affine);
    vtkNew<vtkTransformPolyDataFilter> mapped;
    mapped->SetInputConnection(sphere->GetOutputPort());
    mapped->SetTransform(xf);
    vtkNew<vtkPolyDataMapper> mapper;
    mapper->SetInputConnection(mapped->GetOutputPort());
    vtkNew<vtkActor> actor;
    actor->SetMapper(mapper);
    actor->GetProperty()->SetRepresentationToWireframe();
    actor->GetProperty()->SetColor(0.65 + 0.35 * r, 0.65 + 0.35 * g, 0.65 + 0.35 * b);
    actor->GetProperty()->LightingOff();  // a wire's colour, not its shading
    ren->AddActor(actor);
  };
  // The sphere the calibrated samples should lie on (the model field's magnitude), and the fitted
  // ellipsoid the raw ones lie on: raw = S h + offset over |h| = field.
  wire(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero(), 0.1, 0.55, 0.25);
  wire(S, offset, 0.47, 0.12, 0.08);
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
  caption->SetInput(
      (title + ": red raw with the fitted ellipsoid, blue calibrated, green |B| sphere").c_str());
  font(caption->GetTextProperty(), 24);
  caption->GetTextProperty()->SetColor(0.1, 0.1, 0.1);
  caption->SetDisplayPosition(20, kHeight - 40);
  ren->AddActor2D(caption);
  ren->ResetCamera();
  ren->GetActiveCamera()->Azimuth(35);
  ren->GetActiveCamera()->Elevation(25);
  ren->GetActiveCamera()->Zoom(0.85);
  // Drawn in the charts' window (a second window would be a second GL context: ~0.1 s), its
  // chart renderer set aside meanwhile.
  vtkRenderWindow* win = g_view->GetRenderWindow();
  struct Swap {
    vtkRenderWindow* win;
    vtkRenderer *charts, *mine;
    Swap(vtkRenderWindow* w, vtkRenderer* c, vtkRenderer* m) : win(w), charts(c), mine(m) {
      win->RemoveRenderer(charts);
      win->AddRenderer(mine);
    }
    ~Swap() {
      win->RemoveRenderer(mine);
      win->AddRenderer(charts);
    }
  } swap(win, g_view->GetRenderer(), ren);
  win->Render();
  if (!png.empty()) write_png(png, win);
}

// The plots are queued while their data is prepared, then drawn by this process and forks of it
// at once, each with its own view: rendering is Mesa's software rasteriser and PNG encoding,
// CPU-bound and mostly single-threaded.
using PlotJob = std::function<void()>;
std::vector<PlotJob>* g_jobs = nullptr;

void chart_png(const fs::path& png, const std::string& title, const std::string& xlabel,
               const std::string& ylabel, const std::vector<Series>& series, bool equal,
               std::optional<std::pair<double, double>> y_range = std::nullopt,
               std::optional<std::pair<double, double>> x_range = std::nullopt) {
  g_jobs->push_back(
      [=] { draw_chart_png(png, title, xlabel, ylabel, series, equal, y_range, x_range); });
}

void cloud3d_png(const fs::path& png, const std::vector<Eigen::Vector3d>& raw,
                 const std::vector<Eigen::Vector3d>& cal, double field, const std::string& title,
                 const Eigen::Matrix3d& S, const Eigen::Vector3d& offset) {
  g_jobs->push_back([=] { draw_cloud3d_png(png, raw, cal, field, title, S, offset); });
}

// Draws the jobs not yet taken, one at a time, in one view: `next` (shared by the processes
// drawing) hands out the job indices, so a process that drew quick charts takes more of them.
void draw_jobs(const std::vector<PlotJob>& jobs, std::atomic<size_t>& next) {
  ChartView view;
  for (size_t i; (i = next.fetch_add(1)) < jobs.size();) jobs[i]();
}

// What fn threw, "" when nothing.
std::string failure_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

// The jobs drawn by this process and forks of it, one per core up to 4 (none opens a window
// before the fork: each makes its own display connection and GL context). A failure in any is
// thrown here; without a fork everything is drawn here.
void draw_in_processes(const std::vector<PlotJob>& jobs) {
  const size_t cores = std::clamp<size_t>(std::thread::hardware_concurrency(), 1, 4);
  const size_t n = std::min(cores, (jobs.size() + 3) / 4);  // a GL context is worth 4 charts
  void* shared = ::mmap(nullptr, sizeof(std::atomic<size_t>), PROT_READ | PROT_WRITE,
                        MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  if (shared == MAP_FAILED) {
    std::atomic<size_t> next{0};
    return draw_jobs(jobs, next);
  }
  struct Unmap {
    void* p;
    ~Unmap() { ::munmap(p, sizeof(std::atomic<size_t>)); }
  } unmap{shared};
  auto& next = *new (shared) std::atomic<size_t>(0);
  struct Child {
    pid_t pid;
    int err;
  };
  std::vector<Child> children;
  for (size_t k = 1; k < n; ++k) {
    int err[2];
    if (::pipe(err) != 0) break;
    const pid_t pid = ::fork();
    if (pid == 0) {
      ::close(err[0]);
      const std::string why = failure_of([&] { draw_jobs(jobs, next); });
      const bool told = !why.empty() && ::write(err[1], why.data(), why.size()) > 0;
      ::_exit(why.empty() ? 0 : told ? 1 : 2);  // no atexit handlers or static destructors run
    }
    ::close(err[1]);
    if (pid < 0) {
      ::close(err[0]);
      break;
    }
    children.push_back({pid, err[0]});
  }
  std::string error = failure_of([&] { draw_jobs(jobs, next); });
  for (const auto& c : children) {
    std::string theirs;
    char b[512];
    for (ssize_t k; (k = ::read(c.err, b, sizeof b)) > 0;) theirs.append(b, static_cast<size_t>(k));
    ::close(c.err);
    int status = 0;
    while (::waitpid(c.pid, &status, 0) < 0 && errno == EINTR) {
    }
    if (error.empty() && (!WIFEXITED(status) || WEXITSTATUS(status) != 0))
      error = theirs.empty() ? "the plotting process died" : theirs;
  }
  if (!error.empty()) throw Error(error);
}

// A sine's target register holds its offset; the reference it follows is offset + A sin(2 pi f t)
// from the step's start (steps.csv) for its duration (the profile's step). Drawn in its place.
void sine_references(const fs::path& root, const nlohmann::json& man,
                     const std::vector<double>& t_s, std::array<std::vector<double>, 3>& target) {
  const std::string file = man.value("profile", nlohmann::json::object()).value("file", "");
  const auto starts = read_steps((root / "steps.csv").string());
  if (file.empty() || starts.empty() || !fs::exists(file)) return;
  Profile p;
  try {
    p = load_profile(file);
  } catch (const std::exception&) {
    return;  // the profile changed or went: the registers' targets stay
  }
  if (p.sha256 != man["profile"].value("sha256", "")) return;
  for (const auto& st : starts) {
    if (st.step == 0 || st.step > p.steps.size()) continue;
    const Step& s = p.steps[st.step - 1];
    if (s.kind != Step::Kind::kSine) continue;
    auto& tg = target[static_cast<size_t>(s.axis)];
    for (size_t i = 0; i < t_s.size(); ++i)
      if (t_s[i] >= st.t_s && t_s[i] <= st.t_s + s.duration_s)
        tg[i] = s.offset_deg +
                s.amplitude_deg * std::sin(2 * M_PI * s.frequency_hz * (t_s[i] - st.t_s));
  }
}

// The plots of one run's or unit's folder (mag.csv, calibration.json, filtered.csv present);
// `root` holds the run's manifest, table.csv and steps.csv.
std::vector<std::string> render_plots(const fs::path& dir, const fs::path& root,
                                      const nlohmann::json& man) {
  std::vector<std::string> pngs;
  std::vector<PlotJob> jobs;
  struct Queue {
    explicit Queue(std::vector<PlotJob>* j) { g_jobs = j; }
    ~Queue() { g_jobs = nullptr; }
  } queue(&jobs);
  const auto mag = app::read_csv((dir / "mag.csv").string());
  const auto cal =
      analysis::calibration_from_json(load_json_file((dir / "calibration.json").string()));
  const auto mx = mag.values("x_gauss"), my = mag.values("y_gauss"), mz = mag.values("z_gauss");
  const auto tm = mag.values("t_s");
  // The field the calibrated samples should have: the run's model field, else the fit's.
  const auto cal_json = load_json_file((dir / "calibration.json").string());
  const double field = model_field_gauss(cal_json, cal);
  std::vector<Eigen::Vector3d> raw3, cal3;
  for (size_t i = 0; i < mx.size(); ++i) {
    raw3.emplace_back(mx[i], my[i], mz[i]);
    cal3.push_back(cal.apply(raw3.back()));
  }
  // Samples taken while the table held still: the calibration's points, without the
  // transitions' smear.
  std::vector<char> held(mx.size(), 1);
  if (app::csv_exists((root / "table.csv").string())) {
    const auto tab = app::read_csv((root / "table.csv").string());
    const auto tt = tab.values("t_s");
    const auto r0 = tab.values("roll_rate_dps"), r1 = tab.values("pitch_rate_dps"),
               r2 = tab.values("yaw_rate_dps");
    for (size_t i = 0; i < tm.size(); ++i) {
      const auto it = std::lower_bound(tt.begin(), tt.end(), tm[i]);
      const size_t k = std::min<size_t>(static_cast<size_t>(it - tt.begin()), tt.size() - 1);
      held[i] = std::abs(r0[k]) < 0.5 && std::abs(r1[k]) < 0.5 && std::abs(r2[k]) < 0.5;
    }
  }
  std::vector<Eigen::Vector3d> raw_held, cal_held;
  for (size_t i = 0; i < raw3.size(); ++i)
    if (held[i]) raw_held.push_back(raw3[i]), cal_held.push_back(cal3[i]);
  if (raw_held.size() < 100) raw_held = raw3, cal_held = cal3;
  cloud3d_png(dir / "cloud_3d.png", raw_held, cal_held, field,
              "Held samples (" + cal.method + " fit)", cal.matrix.inverse(), cal.offset);
  // Projections at equal scales: the calibrated samples fill the disc of the model field's
  // radius (drawn); the raw ones the fitted ellipsoid's shadow (drawn).
  auto projection = [&](int i, int j, const char* name, const char* xl, const char* yl) {
    Series raw{"raw", {}, {}, 200, 60, 40}, calibrated{"calibrated", {}, {}, 30, 90, 200};
    for (size_t k = 0; k < raw3.size(); ++k) {
      raw.x.push_back(raw3[k](i)), raw.y.push_back(raw3[k](j));
      calibrated.x.push_back(cal3[k](i)), calibrated.y.push_back(cal3[k](j));
    }
    Series circle{"model field |B| = " + num_text(field) + " G", {}, {}, 20, 140, 60, false};
    Series shadow{"fitted ellipsoid (raw)", {}, {}, 120, 30, 20, false};
    // (raw - o)^T A (raw - o) = 1 with A = M^T M / |B|^2; its shadow on the (i, j) plane is the
    // ellipse of the Schur complement of A's third row and column.
    const int k = 3 - i - j;
    const Eigen::Matrix3d A = cal.matrix.transpose() * cal.matrix / (field * field);
    Eigen::Matrix2d S;
    S << A(i, i) - A(i, k) * A(k, i) / A(k, k), A(i, j) - A(i, k) * A(k, j) / A(k, k),
        A(j, i) - A(j, k) * A(k, i) / A(k, k), A(j, j) - A(j, k) * A(k, j) / A(k, k);
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(S);
    const bool ellipse = es.info() == Eigen::Success && es.eigenvalues().minCoeff() > 0;
    const Eigen::Matrix2d half =
        ellipse ? Eigen::Matrix2d(es.operatorInverseSqrt()) : Eigen::Matrix2d::Zero();
    for (int q = 0; q <= 360; ++q) {
      const double th = q * M_PI / 180;
      circle.x.push_back(field * std::cos(th)), circle.y.push_back(field * std::sin(th));
      if (!ellipse) continue;
      const Eigen::Vector2d e = Eigen::Vector2d(cal.offset(i), cal.offset(j)) +
                                half * Eigen::Vector2d(std::cos(th), std::sin(th));
      shadow.x.push_back(e.x()), shadow.y.push_back(e.y());
    }
    std::vector<Series> all = {raw, calibrated, circle};
    if (ellipse) all.push_back(shadow);
    chart_png(dir / name,
              std::string("Samples in the sensor's ") + xl[0] + "-" + yl[0] +
                  " plane, equal scales (method: " + cal.method + ")",
              std::string(xl) + " (gauss)", std::string(yl) + " (gauss)", all, true);
  };
  projection(0, 1, "cloud_xy.png", "x", "y");
  projection(1, 2, "cloud_yz.png", "y", "z");
  {  // |B| against time, raw and calibrated, with the model's and the residual gate's band
    Series braw{"raw |B|", tm, {}, 200, 60, 40}, bcal{"calibrated |B|", tm, {}, 30, 90, 200};
    for (size_t i = 0; i < raw3.size(); ++i)
      braw.y.push_back(raw3[i].norm()), bcal.y.push_back(cal3[i].norm());
    const std::vector<double> ends = {tm.front(), tm.back()};
    Series model{"model field", ends, {field, field}, 20, 140, 60, false, 0, 3};
    Series lo{"\u00b11.5 % (residual gate)",
              ends,
              {field * 0.985, field * 0.985},
              230,
              120,
              0,
              false,
              0,
              4};
    Series hi{"", ends, {field * 1.015, field * 1.015}, 230, 120, 0, false, 0, 4};
    // The scale is the calibrated samples' and the band's (the raw |B|, hard iron and all, may
    // lie far off it and would squash the band to a hairline): raw points beyond are off the
    // chart, their spread is in cloud_xy.png.
    std::vector<double> sorted = bcal.y;
    std::sort(sorted.begin(), sorted.end());
    const double lo_y = std::min(field * 0.97, sorted[sorted.size() / 500]),
                 hi_y = std::max(field * 1.03, sorted[sorted.size() * 499 / 500]);
    const double pad = 0.15 * (hi_y - lo_y);
    chart_png(dir / "field_norm.png", "Field magnitude against time (scale: the calibrated |B|)",
              "t (s)", "|B| (gauss)", {braw, bcal, model, lo, hi}, false,
              std::pair{lo_y - pad, hi_y + pad});
  }
  {  // Residual histogram: calibrated |B| against the model field, % of it
    constexpr int kBins = 41;
    std::vector<double> res_pct;
    for (const auto& c : cal_held) res_pct.push_back(100 * (c.norm() / field - 1));
    std::vector<double> sorted = res_pct;
    std::sort(sorted.begin(), sorted.end());
    const double span = std::max(
        {std::abs(sorted[sorted.size() / 200]), std::abs(sorted[sorted.size() * 199 / 200]), 0.1});
    Series bars{"samples while held", {}, {}, 30, 90, 200, true, VTK_MARKER_SQUARE, 6};
    std::vector<double> count(kBins, 0);
    for (double r : res_pct) {
      const int b = static_cast<int>(std::floor((r + span) / (2 * span) * kBins));
      if (b >= 0 && b < kBins) count[static_cast<size_t>(b)] += 1;
    }
    Series line{"", {}, {}, 30, 90, 200, false};
    for (int b = 0; b < kBins; ++b) {
      const double x = -span + (b + 0.5) * 2 * span / kBins;
      line.x.push_back(x), line.y.push_back(count[static_cast<size_t>(b)]);
    }
    bars.x = line.x, bars.y = line.y;
    // The residual gate's RMS limit either side, drawn over the bars.
    const double top = *std::max_element(count.begin(), count.end());
    Series gate_lo{
        "\u00b11.5 % (residual gate, RMS)", {-1.5, -1.5}, {0, top}, 230, 120, 0, false, 0, 4};
    Series gate_hi{"", {1.5, 1.5}, {0, top}, 230, 120, 0, false, 0, 4};
    chart_png(dir / "residual_histogram.png",
              "Calibration residual: calibrated |B| against the model field", "residual (%)",
              "samples", {line, bars, gate_lo, gate_hi}, false);
  }
  {  // Coverage: the 48 equal-area cells the quality gate counts, hit or empty
    std::array<int, 48> hits{};
    for (const auto& c : cal3)
      if (const int cell = analysis::sphere_cell(c); cell >= 0) ++hits[static_cast<size_t>(cell)];
    Series hit{"hit", {}, {}, 30, 90, 200, true, VTK_MARKER_SQUARE, 38};
    Series empty{"empty", {}, {}, 220, 60, 40, true, VTK_MARKER_CROSS, 30};
    size_t n_hit = 0;
    for (int band = 0; band < 6; ++band)
      for (int sector = 0; sector < 8; ++sector) {
        Series& into = hits[static_cast<size_t>(band * 8 + sector)] ? hit : empty;
        into.x.push_back(-180 + (sector + 0.5) * 45);
        into.y.push_back(-1 + (band + 0.5) / 3.0);
        n_hit += &into == &hit;
      }
    chart_png(dir / "coverage.png",
              "Sphere coverage: " + std::to_string(n_hit) + " of 48 equal-area cells hit",
              "azimuth of the calibrated field (deg)", "sin(elevation)", {hit, empty}, false,
              std::pair{-1.0, 1.0});
  }
  const auto f = app::read_csv((dir / "filtered.csv").string());
  const auto t = f.values("t_s");
  if (t.empty()) throw Error((dir / "filtered.csv").string() + ": no rows");
  // The filter's input, the calibrated samples, from mag.csv: filtered.csv's rows are a run of
  // mag.csv's (the samples the table's truth spans), written from the same times.
  const size_t first = static_cast<size_t>(std::find(tm.begin(), tm.end(), t.front()) - tm.begin());
  if (first + t.size() > tm.size() || tm[first + t.size() - 1] != t.back())
    throw Error((dir / "filtered.csv").string() +
                ": its times are not a run of mag.csv's (files from different runs?)");
  auto calibrated = [&](int k) {
    std::vector<double> v(t.size());
    for (size_t i = 0; i < t.size(); ++i) v[i] = cal3[first + i](k);
    return v;
  };
  // RMS against truth in the legend: the number the plot is about.
  auto rms_against = [&](const std::vector<double>& a, const std::vector<double>& b) {
    double ss = 0;
    for (size_t i = 0; i < a.size(); ++i) ss += (a[i] - b[i]) * (a[i] - b[i]);
    return num_text(std::sqrt(ss / static_cast<double>(std::max<size_t>(a.size(), 1))));
  };
  // The zoomed window: the 4 s in which the expected field changes most (summed over the axes'
  // ranges), where following the motion is hardest.
  std::pair<double, double> zoom{t.front(), std::min(t.back(), t.front() + 4.0)};
  {
    std::array<std::vector<double>, 3> e = {f.values("x_expected"), f.values("y_expected"),
                                            f.values("z_expected")};
    double best = -1;
    const size_t step = std::max<size_t>(1, t.size() / 400);
    for (size_t i = 0, j = 0; i < t.size(); i += step) {
      while (j < t.size() && t[j] < t[i] + 4.0) ++j;
      double span = 0;
      for (const auto& v : e) {
        const auto [lo, hi] =
            std::minmax_element(v.begin() + static_cast<long>(i), v.begin() + static_cast<long>(j));
        span += *hi - *lo;
      }
      if (span > best) best = span, zoom = {t[i], t[i] + 4.0};
    }
  }
  for (int k = 0; k < 3; ++k) {
    const std::string a(1, "xyz"[k]);
    const auto yc = calibrated(k), yf = f.values(a + "_filtered"), ye = f.values(a + "_expected");
    const std::vector<Series> ss = {
        {"calibrated (input), RMS error " + rms_against(yc, ye) + " G", t, yc, 150, 150, 150},
        {"expected from table truth", t, ye, 20, 160, 60, false},
        {"filtered (current model), RMS error " + rms_against(yf, ye) + " G", t, yf, 30, 90, 200,
         false}};
    chart_png(dir / ("filter_" + a + ".png"), "Filter on the " + a + " axis: before and after",
              "t (s)", a + " (gauss)", ss, false);
    chart_png(dir / ("filter_" + a + "_zoom.png"),
              "Filter on the " + a + " axis, zoomed: " + num_text(zoom.first) + " to " +
                  num_text(zoom.second) + " s",
              "t (s)", a + " (gauss)", ss, false, std::nullopt, zoom);
  }
  {  // Roll from the field (eq 3) against the table's roll
    const auto rt = f.values("roll_truth_deg"), rr = f.values("roll_raw_deg"),
               rf = f.values("roll_filtered_deg");
    chart_png(dir / "roll.png", "Roll from the field (eq 3) against the table's", "t (s)",
              "roll (deg)",
              {{"from calibrated samples", t, rr, 150, 150, 150},
               {"table (truth)", t, rt, 20, 160, 60, false},
               {"from filtered samples", t, rf, 30, 90, 200, false}},
              false);
  }
  if (f.has("held") && f.has("heading_error_cal_deg")) {  // a compass's heading error at holds
    const auto held_f = f.values("held"), hr = f.values("heading_error_raw_deg"),
               hc = f.values("heading_error_cal_deg");
    Series raw_h{"", {}, {}, 200, 60, 40}, cal_h{"", {}, {}, 30, 90, 200};
    double ss_r = 0, ss_c = 0;
    for (size_t i = 0; i < t.size(); ++i)
      if (held_f[i] > 0) {
        raw_h.x.push_back(t[i]), raw_h.y.push_back(hr[i]), ss_r += hr[i] * hr[i];
        cal_h.x.push_back(t[i]), cal_h.y.push_back(hc[i]), ss_c += hc[i] * hc[i];
      }
    if (!raw_h.x.empty()) {
      const double n = static_cast<double>(raw_h.x.size());
      raw_h.name = "field as sent, RMS " + num_text(std::sqrt(ss_r / n)) + " deg";
      cal_h.name = "calibrated, RMS " + num_text(std::sqrt(ss_c / n)) + " deg";
      chart_png(dir / "heading_error.png",
                "Heading error at the holds, before and after calibration (tilt from truth)",
                "t (s)", "heading error (deg)", {raw_h, cal_h}, false);
      pngs.push_back("heading_error.png");
    }
  }
  Series err_raw{"calibrated - expected", t, {}, 150, 150, 150},
      err_f{"filtered - expected", t, {}, 30, 90, 200, false};
  Series jumps{
      "jump points (rejected by the filter)", {}, {}, 220, 60, 40, true, VTK_MARKER_CROSS, 9};
  const auto xc = calibrated(1), xf = f.values("y_filtered"), xe = f.values("y_expected");
  const auto rej = f.values("y_rejected");
  std::vector<double> abs_f;
  for (size_t i = 0; i < t.size(); ++i) {
    err_raw.y.push_back(xc[i] - xe[i]), err_f.y.push_back(xf[i] - xe[i]);
    abs_f.push_back(std::abs(xf[i] - xe[i]));
    if (rej[i] > 0) jumps.x.push_back(t[i]), jumps.y.push_back(xc[i] - xe[i]);
  }
  // The scale is the filtered error's (5x its 99th percentile): jump points, far outside, are
  // marked where they fall within it and do not squash the band.
  std::sort(abs_f.begin(), abs_f.end());
  const double band = 5 * std::max(abs_f[abs_f.size() * 99 / 100], 1e-6);
  chart_png(dir / "filter_y_error.png", "Filter error on the y axis (scale: the filtered band)",
            "t (s)", "error (gauss)", {err_raw, err_f, jumps}, false, std::pair{-band, band});
  if (app::csv_exists((root / "table.csv").string())) {
    const auto tab = app::read_csv((root / "table.csv").string());
    const auto tt = tab.values("t_s");
    std::array<std::vector<double>, 3> target = {tab.values("roll_target_deg"),
                                                 tab.values("pitch_target_deg"),
                                                 tab.values("yaw_target_deg")};
    sine_references(root, man, tt, target);
    chart_png(dir / "table.png", "Turntable: commanded target (a sine's own curve) and actual",
              "t (s)", "angle (deg)",
              {{"roll actual", tt, tab.values("roll_deg"), 200, 60, 40, false},
               {"roll target", tt, target[0], 240, 170, 150, false},
               {"pitch actual", tt, tab.values("pitch_deg"), 30, 90, 200, false},
               {"pitch target", tt, target[1], 150, 180, 240, false},
               {"yaw actual", tt, tab.values("yaw_deg"), 20, 140, 60, false},
               {"yaw target", tt, target[2], 150, 220, 160, false}},
              false);
    // Settling and tracking: each axis against its target while the profile holds it there or
    // has it follow a sine (steps.csv's kinds); during moves and spins the distance still to go
    // says nothing of the controller and is left out (table.png shows them).
    const auto starts = read_steps((root / "steps.csv").string());
    std::vector<char> judged(tt.size(), starts.empty() || starts.front().kind.empty() ? 1 : 0);
    for (size_t k = 0; k < starts.size(); ++k) {
      if (starts[k].kind != "hold" && starts[k].kind != "sine") continue;
      const double t0 = starts[k].t_s,
                   t1 = k + 1 < starts.size() ? starts[k + 1].t_s : tt.back() + 1;
      for (size_t i = 0; i < tt.size(); ++i)
        if (tt[i] >= t0 && tt[i] < t1) judged[i] = 1;
    }
    std::vector<Series> follow;
    const char* names[3] = {"roll", "pitch", "yaw"};
    const unsigned char colours[3][3] = {{200, 60, 40}, {30, 90, 200}, {20, 140, 60}};
    for (int a = 0; a < 3; ++a) {
      const std::string ax = names[a];
      const auto act = tab.values(ax + "_deg");
      const auto& tgt = target[static_cast<size_t>(a)];
      Series e{ax, {}, {}, colours[a][0], colours[a][1], colours[a][2], true, 0, 3};
      for (size_t i = 0; i < act.size(); ++i)
        if (judged[i]) e.x.push_back(tt[i]), e.y.push_back(act[i] - tgt[i]);
      follow.push_back(std::move(e));
    }
    chart_png(dir / "following_error.png",
              "Settling at the holds and tracking in the sines: actual minus target (moves left "
              "out)",
              "t (s)", "error (deg)", follow, false);
    pngs.push_back("table.png");
    pngs.push_back("following_error.png");
  }
  draw_in_processes(jobs);
  pngs.insert(
      pngs.begin(),
      {"cloud_3d.png", "cloud_xy.png", "cloud_yz.png", "field_norm.png", "residual_histogram.png",
       "coverage.png", "filter_x.png", "filter_x_zoom.png", "filter_y.png", "filter_y_zoom.png",
       "filter_z.png", "filter_z_zoom.png", "filter_y_error.png", "roll.png"});
  return pngs;
}

// A control chart (individuals): the values against their runs' start time, the centre line, the
// control limits at 3 sigma (sigma from the moving range), the points beyond them named by their
// units' serials, and the profile's limits.
void render_control_chart(const nlohmann::json& c, const fs::path& png) {
  std::vector<PlotJob> jobs;
  struct Queue {
    explicit Queue(std::vector<PlotJob>* j) { g_jobs = j; }
    ~Queue() { g_jobs = nullptr; }
  } queue(&jobs);
  const auto y = c.at("values").get<std::vector<double>>();
  if (y.empty()) throw Error("no values to draw");
  std::vector<double> x = c.value("hours", std::vector<double>{});
  if (x.size() != y.size()) {
    x.resize(y.size());
    for (size_t i = 0; i < x.size(); ++i) x[i] = static_cast<double>(i);
  }
  const double span = std::max(1e-3, x.back() - x.front());
  const double x0 = x.front() - 0.03 * span, x1 = x.back() + 0.03 * span;
  const std::vector<double> ends{x0, x1};
  auto level = [&](const std::string& name, double v, unsigned char r, unsigned char g,
                   unsigned char b) {
    return Series{name, ends, {v, v}, r, g, b, false};
  };
  std::vector<Series> series{Series{"value", x, y, 30, 90, 200, true}};
  const double mean = c.at("mean").get<double>(), sigma = c.at("sigma").get<double>();
  series.push_back(level("centre " + num_text(mean), mean, 0, 0, 0));
  if (sigma > 0) {
    series.push_back(level("UCL (3 sigma, MR/1.128)", mean + 3 * sigma, 150, 150, 150));
    series.push_back(level("LCL", mean - 3 * sigma, 150, 150, 150));
  }
  const auto beyond = c.value("beyond", std::vector<size_t>{});
  if (!beyond.empty()) {
    const auto units = c.value("units", std::vector<std::string>{});
    std::vector<double> bx, by;
    std::string names;
    for (size_t i : beyond) {
      bx.push_back(x[i]), by.push_back(y[i]);
      if (i < units.size() && names.size() < 60) names += (names.empty() ? "" : " ") + units[i];
    }
    series.push_back(Series{"beyond: " + names, bx, by, 220, 30, 30, true});
  }
  if (c.contains("low") && c["low"].is_number())
    series.push_back(level("low limit " + num_text(c["low"]), c["low"], 200, 30, 30));
  if (c.contains("high") && c["high"].is_number())
    series.push_back(level("high limit " + num_text(c["high"]), c["high"], 200, 30, 30));
  chart_png(png, "Individuals chart: " + c.value("title", std::string()),
            "hours after the first run", c.value("measurement", std::string()), series, false,
            std::nullopt, std::pair{x0, x1});
  draw_in_processes(jobs);
}

}  // namespace

}  // namespace hilbench::bench

extern "C" __attribute__((visibility("default"))) void hilbench_render_control_chart(
    const nlohmann::json& chart, const std::string& png, std::string& error) {
  try {
    hilbench::bench::render_control_chart(chart, png);
  } catch (const std::exception& e) {
    error = e.what();
  }
}

// The module's entry points, found by name after dlopen (report.cpp).
extern "C" __attribute__((visibility("default"))) void hilbench_render_plots(
    const std::string& dir, const std::string& root, const nlohmann::json& manifest,
    std::vector<std::string>& pngs, std::string& error) {
  try {
    pngs = hilbench::bench::render_plots(dir, root, manifest);
  } catch (const std::exception& e) {
    error = e.what();
  }
}

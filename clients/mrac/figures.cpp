#include "figures.hpp"

#include <algorithm>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "gnuplot.hpp"

namespace nanomrac::cli {

void write_figures(const std::string& prefix, const sim::Trace& tr, const FigureInfo& c) {
  // Estimates decimated to 2 kHz (Fig. 10); the response of the last two periods at full rate (Fig. 11).
  const TempFile data("mrac-sim");
  const std::string& tmp = data.path();
  {
    std::ofstream f(tmp);
    f << std::setprecision(9);
    const std::size_t n = tr.t.size();
    const std::size_t every = std::max<std::size_t>(1, n / 20000);
    const double tail = tr.t.empty() ? 0.0 : tr.t.back() - 2.0 / c.fr_hz;
    for (std::size_t i = 0; i < n; ++i)
      if (i % every == 0 || tr.t[i] >= tail)
        f << tr.t[i] << ' ' << tr.b0[i] << ' ' << tr.a1[i] << ' ' << tr.a0[i] << ' ' << tr.r[i] << ' ' << tr.ym[i]
          << ' ' << tr.y[i] << ' ' << (tr.y[i] - tr.ym[i]) << '\n';
  }
  const double tc = c.change_time_s;
  const bool change = c.has_change;
  auto truth_line = [&](double before, double after) {
    std::ostringstream s;
    s << "(x < " << (change ? tc : 1e9) << " ? " << before << " : " << after << ")";
    return s.str();
  };
  const double t_end = tr.t.empty() ? 0.0 : tr.t.back();
  std::ostringstream s;
  s << std::setprecision(10);
  s << "set terminal pngcairo size 900,800 font 'Sans,10'\nset grid\n"
    << "set output " << gnuplot_quote(prefix + "_estimates.png") << "\n"
    << "set multiplot layout 3,1 title 'Estimated parameters: " << c.name << ", " << c.amplitude_um
    << " um " << c.fr_hz << " Hz triangle (dashed: truth)'\n"
    << "set ylabel 'b_0 (um/s^2V)'\nplot " << gnuplot_quote(tmp) << " using 1:2 with lines lw 1.5 title 'b0 estimate', "
    << truth_line(c.truth_before.b0, c.truth_after.b0) << " with lines dt 2 lc rgb 'black' title 'truth'\n"
    << "set ylabel 'a_1 (1/s)'\nplot " << gnuplot_quote(tmp) << " using 1:3 with lines lw 1.5 title 'a1 estimate', "
    << truth_line(c.truth_before.a1, c.truth_after.a1) << " with lines dt 2 lc rgb 'black' title 'truth'\n"
    << "set ylabel 'a_0 (1/s^2)'\nset xlabel 'time (s)'\nplot " << gnuplot_quote(tmp)
    << " using 1:4 with lines lw 1.5 title 'a0 estimate', " << truth_line(c.truth_before.a0, c.truth_after.a0)
    << " with lines dt 2 lc rgb 'black' title 'truth'\nunset multiplot\n"
    << "set output " << gnuplot_quote(prefix + "_response.png") << "\nunset xlabel\n"
    << "set multiplot layout 2,1 title 'Stationary response, last two periods'\n"
    << "set xrange [" << t_end - 2.0 / c.fr_hz << ":" << t_end << "]\n"
    << "set ylabel 'position (um)'\nplot " << gnuplot_quote(tmp) << " using 1:5 with lines dt 3 title 'r', '' using 1:6 with lines lw 1.5 title 'y_m', '' using 1:7 with lines lw 1.5 title 'y (measured)'\n"
    << "set ylabel 'e = y - y_m (um)'\nset xlabel 'time (s)'\nplot " << gnuplot_quote(tmp)
    << " using 1:8 with lines lw 1.5 title 'e'\nunset multiplot\n";
  run_gnuplot(s.str());
}


}  // namespace nanomrac::cli
